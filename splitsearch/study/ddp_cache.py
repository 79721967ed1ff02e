"""The main job's finalist DDPs kept by content (``RUN/ddp_cache/KEY/``), so that a rerun, or a run
after a kill or Ctrl-C, redoes none that is done (a finalist's DDP at the Table 5.2 grid takes
about a minute; the main job has eight).

The key (:func:`job_key`) is the sha256 of everything that determines the result, as the sweep's
point keys are (:func:`splitsearch.study.sweep.key_document`: the vehicle config after the job's
overrides with the DDP section it runs — ratings, grids, engine-off state, control, mode rule —,
component maps by the sha256 of their files, the cycle's samples, the charge method and SOC
target, the solver constants and the package version) plus the design codes and the plot names.
An entry (``result.json``: the summary, the engine-on share and the plot names;
``trajectory.parquet``; the plots) is written by the worker into ``ddp_cache/.tmp-KEY-PID`` and
renamed into place whole, so an entry is complete or absent; one that cannot be read back is
computed again.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import pandas as pd

from splitsearch.study import report
from splitsearch.study.jobs import DDPJob
from splitsearch.study.pipeline import _ddp_setup, load_cycle
from splitsearch.study.sweep import key_document

CACHE = "ddp_cache"
SCHEMA = "splitsearch-finalist-ddp-1"


def job_key(job: DDPJob) -> str:
    """sha256 of the canonical JSON of the job's inputs (module docstring)."""
    trace = load_cycle(job.cycle, job.end_s)
    _, config, section, _ = _ddp_setup(job)
    doc = {"schema": SCHEMA, "inputs": key_document(config.model_copy(update={"ddp": section}), trace, job.charge, job.soc_target),
           "design": job.design, "mode2": job.mode2, "plots": job.plots, "plot_prefix": job.plot_prefix}
    text = json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def clear_staging(run_dir: Path) -> None:
    """Remove the half-written entries a killed run left (the main job's sole-writer lock is held)."""
    for path in (Path(run_dir) / CACHE).glob(".tmp-*"):
        shutil.rmtree(path, ignore_errors=True)


def staging(run_dir: Path, key: str) -> Path:
    """A fresh folder for one entry's files before it is renamed into place (:func:`commit`)."""
    folder = Path(run_dir) / CACHE / f".tmp-{key}-{os.getpid()}"
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    return folder


def commit(run_dir: Path, key: str, folder: Path, summary: dict, trajectory: pd.DataFrame, engine_on_share: float, plots: list[str]) -> dict:
    """Write the entry's record and trajectory into ``folder`` and rename it into place; returns
    the entry as :func:`read` does."""
    if len(trajectory):
        trajectory.to_parquet(folder / "trajectory.parquet", index=False)
    record = {"key": key, "summary": summary, "engine_on_share": engine_on_share, "plots": plots, "trajectory": bool(len(trajectory))}
    (folder / "result.json").write_text(json.dumps(record, default=report.json_default))
    final = Path(run_dir) / CACHE / key
    shutil.rmtree(final, ignore_errors=True)
    os.rename(folder, final)
    return read(run_dir, key)


def read(run_dir: Path, key: str) -> dict | None:
    """The entry of ``key``: {summary, engine_on_share, plots (paths), trajectory (a frame)}; None
    where it is missing or cannot be read whole (then it is computed again)."""
    folder = Path(run_dir) / CACHE / key
    try:
        record = json.loads((folder / "result.json").read_text(encoding="utf-8"))
        if not (isinstance(record, dict) and record.get("key") == key and isinstance(record.get("summary"), dict)):
            return None
        plots = [folder / str(name) for name in record["plots"]]
        if any("/" in str(name) or not p.is_file() for name, p in zip(record["plots"], plots)):
            return None
        trajectory = pd.read_parquet(folder / "trajectory.parquet") if record["trajectory"] else pd.DataFrame()
        return {"summary": record["summary"], "engine_on_share": float(record["engine_on_share"]), "plots": plots, "trajectory": trajectory}
    except Exception:  # missing, truncated, not JSON, a corrupt Parquet file (pyarrow raises several types): compute again
        return None

