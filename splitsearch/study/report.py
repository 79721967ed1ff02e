"""All file reading and writing of run folders: stage tables (Parquet + CSV) and ``summary.json``.

Every file is written to a temporary file in the same folder and renamed into place, so an
interrupted run never leaves a half-written table.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Callable

import pandas as pd

from splitsearch.errors import InputTableError, OutputError

SUMMARY = "summary.json"


def prepare_run_dir(run_dir: Path) -> Path:
    """Create the run folder if needed and check it can be written; raise :class:`OutputError`."""
    run_dir = Path(run_dir)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=run_dir, prefix=".probe-", delete=True):
            pass
    except OSError as exc:
        raise OutputError(f"cannot write to run folder {str(run_dir)!r}: {exc.strerror or exc}") from None
    return run_dir


def _atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_table(frame: pd.DataFrame, run_dir: Path, name: str) -> list[Path]:
    """Write ``name.parquet`` and ``name.csv`` atomically; return their paths."""
    run_dir = prepare_run_dir(run_dir)
    parquet, csv = run_dir / f"{name}.parquet", run_dir / f"{name}.csv"
    try:
        _atomic_write(parquet, lambda p: frame.to_parquet(p, index=False))
        _atomic_write(csv, lambda p: frame.to_csv(p, index=False))
    except OSError as exc:
        raise OutputError(f"cannot write {name} tables in {str(run_dir)!r}: {exc.strerror or exc}") from None
    return [parquet, csv]


def read_table(run_dir: Path, name: str, hint: str = "") -> pd.DataFrame:
    """Read ``name.parquet`` from a run folder; raise :class:`InputTableError` if it is missing."""
    path = Path(run_dir) / f"{name}.parquet"
    if not path.is_file():
        raise InputTableError(f"missing input table {str(path)!r}{'; ' + hint if hint else ''}")
    try:
        return pd.read_parquet(path)
    except Exception as exc:  # pyarrow raises several types for a corrupt file
        raise InputTableError(f"cannot read input table {str(path)!r}: {exc}") from None


def read_summary(run_dir: Path) -> dict:
    path = Path(run_dir) / SUMMARY
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def update_summary(run_dir: Path, key: str, value: dict) -> Path:
    """Set ``summary[key] = value`` in ``summary.json``, keeping what earlier stages wrote."""
    run_dir = prepare_run_dir(run_dir)
    summary = read_summary(run_dir)
    summary[key] = value
    path = run_dir / SUMMARY
    _atomic_write(path, lambda p: p.write_text(json.dumps(summary, indent=2, sort_keys=False) + "\n"))
    return path


def write_json(data: dict, run_dir: Path, name: str) -> Path:
    """Write ``name.json`` atomically."""
    run_dir = prepare_run_dir(run_dir)
    path = run_dir / f"{name}.json"
    _atomic_write(path, lambda p: p.write_text(json.dumps(data, indent=2, default=_json_default) + "\n"))
    return path


def write_text(text: str, path: Path) -> Path:
    """Write a text file (a report) atomically."""
    path = Path(path)
    prepare_run_dir(path.parent)
    _atomic_write(path, lambda p: p.write_text(text))
    return path


def write_frame(frame: pd.DataFrame, run_dir: Path, name: str) -> Path:
    """Write one Parquet file atomically (time series)."""
    run_dir = prepare_run_dir(run_dir)
    path = run_dir / f"{name}.parquet"
    _atomic_write(path, lambda p: frame.to_parquet(p, index=False))
    return path


def _json_default(value):
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
