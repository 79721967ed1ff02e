"""All file reading and writing of run folders: stage tables (Parquet + CSV) and ``summary.json``.

Every file is written to a temporary file in the same folder and renamed into place, so an
interrupted run never leaves a half-written table.
"""

from __future__ import annotations

import json
import math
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


def check_plot_path(path: Path) -> Path:
    """A PNG file path that is not a folder; raise :class:`OutputError` otherwise."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"--out {str(path)!r} is a folder; give a file name such as {str(path / 'show.png')!r}")
    if path.suffix.lower() != ".png":
        raise OutputError(f"--out {str(path)!r}: must end in .png")
    return path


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


def read_table(run_dir: Path, name: str, hint: str = "", columns: tuple[str, ...] = ()) -> pd.DataFrame:
    """Read ``name.parquet`` from a run folder; raise :class:`InputTableError` if it is missing,
    unreadable, lacks one of ``columns``, has a ``passed`` column that is not boolean, or repeats a
    ``design_id``."""
    path = Path(run_dir) / f"{name}.parquet"
    if not path.is_file():
        raise InputTableError(f"missing input table {str(path)!r}{'; ' + hint if hint else ''}")
    try:
        frame = pd.read_parquet(path)
    except Exception as exc:  # pyarrow raises several types for a corrupt file
        raise InputTableError(f"cannot read input table {str(path)!r}: {exc}") from None
    _check_table(frame, path, columns)
    return frame


def _check_table(frame: pd.DataFrame, path: Path, columns: tuple[str, ...]) -> None:
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise InputTableError(f"input table {str(path)!r} lacks column(s) {', '.join(missing)} (has {', '.join(map(str, frame.columns))})")
    if "passed" in frame.columns and not pd.api.types.is_bool_dtype(frame["passed"]):
        raise InputTableError(f"input table {str(path)!r}: column 'passed' must be boolean, got {frame['passed'].dtype}")
    if "design_id" in frame.columns and frame["design_id"].duplicated().any():
        dup = frame.loc[frame["design_id"].duplicated(), "design_id"].iloc[0]
        n = int(frame["design_id"].duplicated().sum())
        raise InputTableError(f"input table {str(path)!r}: {n} duplicated row(s) (design_id {dup!r} repeats); rerun the stage that wrote it")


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
    text = json_text(summary)
    _atomic_write(path, lambda p: p.write_text(text))
    return path


def write_json(data: dict, run_dir: Path, name: str) -> Path:
    """Write ``name.json`` atomically, as strict JSON: see :func:`json_text`."""
    run_dir = prepare_run_dir(run_dir)
    path = run_dir / f"{name}.json"
    text = json_text(data)
    _atomic_write(path, lambda p: p.write_text(text))
    return path


def json_text(data: dict) -> str:
    """Strict JSON (no ``NaN``/``Infinity``, which JSON does not have): a non-finite number is written
    as ``null`` and listed with its value under ``"null_fields"`` (e.g. mpg when no fuel was burned)."""
    nulls: dict[str, str] = {}
    clean = _finite(json.loads(json.dumps(data, default=_json_default)), "", nulls)
    if nulls:
        clean["null_fields"] = {k: f"{v}: not a finite number (for example mpg when no fuel was burned)" for k, v in nulls.items()}
    return json.dumps(clean, indent=2, allow_nan=False) + "\n"


def _finite(value, where: str, nulls: dict):
    if isinstance(value, float) and not math.isfinite(value):
        nulls[where] = str(value)
        return None
    if isinstance(value, dict):
        return {k: _finite(v, f"{where}.{k}" if where else str(k), nulls) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v, f"{where}[{i}]", nulls) for i, v in enumerate(value)]
    return value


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
