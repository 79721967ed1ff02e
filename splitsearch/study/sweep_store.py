"""A sweep's run folder: the point records (``RUN/points/KEY.json``), read back defensively, the
folder's sweep lock, and which of its files are a sweep's reports (:mod:`splitsearch.study.sweep`)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from splitsearch.study import report

POINTS = "points"


def read_point(run_dir: Path, key: str) -> dict | None:
    """The record of point ``key``; None (computed again) where its file is missing, unreadable, not
    UTF-8 JSON, not a record, a record of another point (a file copied over it), or a feasible
    record whose mpg or fuel is not a number >= 0 (or null)."""
    path = Path(run_dir) / POINTS / f"{key}.json"
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        return None
    if not (isinstance(record, dict) and record.get("key") == key):
        return None
    if record.get("status") == "ok" and not all(_figure(record.get(k)) for k in ("soc_corrected_mpg", "fuel_economy_mpg", "fuel_g")):
        return None  # a feasible record carries its figures as numbers >= 0 (NaN, "fast" or -5 mpg used to be reused)
    return record


def _figure(value) -> bool:
    """A record's figure as the sweep writes it: a finite number >= 0, or null (a non-finite one: strict JSON,
    e.g. the mpg of a cut cycle that drives no distance)."""
    return value is None or (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value >= 0)


def sweep_lock(run_dir: Path):
    """One sweep at a time in a run folder (:func:`report.sole_writer` on ``RUN/.sweep.lock``): a second
    one is refused at once rather than racing the first over the same points and reports."""
    return report.sole_writer(run_dir, "sweep", ".sweep.lock", "use another --run")

