"""A sweep's run folder: the point records (``RUN/points/KEY.json``), read back defensively, the
folder's sweep lock, and which of its files are a sweep's reports (:mod:`splitsearch.study.sweep`)."""

from __future__ import annotations

import json
import math
from pathlib import Path

from splitsearch.study import report

POINTS = "points"


def read_point(run_dir: Path, key: str, identity: dict | None = None) -> dict | None:
    """The record of point ``key``; None (computed again) where its file is missing, unreadable, not
    UTF-8 JSON, not a record, a record of another point (a file copied over it, or one whose
    ``identity`` fields — design, ratings, ratios, cycle — differ from the point's: the key hashes
    them, so only an edited record disagrees), or a feasible record whose mpg or fuel is not a
    number >= 0 (or null)."""
    path = Path(run_dir) / POINTS / f"{key}.json"
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        return None
    if not (isinstance(record, dict) and record.get("key") == key):
        return None
    if identity and any(record.get(field) != value for field, value in identity.items()):
        return None
    if record.get("status") == "ok" and not all(_figure(record.get(k)) for k in ("soc_corrected_mpg", "fuel_economy_mpg", "fuel_g")):
        return None  # a feasible record carries its figures as numbers >= 0 (NaN, "fast" or -5 mpg used to be reused)
    return record


def point_identity(task) -> dict:
    """The fields of a point's record that its key determines (a :class:`splitsearch.study.sweep.PointTask`'s
    design, ratings, ratios and cycle), for :func:`read_point`."""
    p = task.point
    return {"design": p.design, "mode2": p.mode2 or "", "mg1_kw": p.mg1_kw, "mg2_kw": p.mg2_kw, "k1": p.k1, "k2": p.k2, "cycle": task.trace.name}


def _figure(value) -> bool:
    """A record's figure as the sweep writes it: a finite number >= 0, or null (a non-finite one: strict JSON,
    e.g. the mpg of a cut cycle that drives no distance)."""
    return value is None or (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value >= 0)


def sweep_lock(run_dir: Path):
    """One sweep at a time in a run folder (:func:`report.sole_writer` on ``RUN/.sweep.lock``): a second
    one is refused at once rather than racing the first over the same points and reports."""
    return report.sole_writer(run_dir, "sweep", ".sweep.lock", "use another --run")

