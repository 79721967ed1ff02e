"""A sweep's run folder: the point records (``RUN/points/KEY.json``), read back defensively, the
folder's sweep lock, and which of its files are a sweep's reports (:mod:`splitsearch.study.sweep`)."""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
from pathlib import Path

from splitsearch.errors import OutputError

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


@contextlib.contextmanager
def sweep_lock(run_dir: Path):
    """One sweep at a time in a run folder (an exclusive ``flock`` on ``RUN/.sweep.lock``): a second
    one is refused at once rather than racing the first over the same points and reports."""
    path = Path(run_dir) / ".sweep.lock"
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise OutputError(f"cannot write to run folder {str(run_dir)!r}: {exc.strerror or exc}") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutputError(f"run folder {str(run_dir)!r} is in use by another sweep; wait for it or use another --run") from None
        yield
    finally:
        os.close(fd)

