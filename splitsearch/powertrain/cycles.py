"""Drive cycles: the shipped ADVISOR 2003 cycles by name, or a user CSV (``time_s,speed_mps``).

Shipped (see ``splitsearch/data/PROVENANCE.md``): FTP75 (UDDS + bag 1 again, no soak), UDDS,
HWFET, US06, UDDSHDV, WVUCITY, WVUSUB, WVUINTER, and FTP75_SOAK (ADVISOR's CYC_FTP with the
10-minute soak). ``load`` takes a shipped name (case-insensitive) or a path to a CSV.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from splitsearch.config import read_text
from splitsearch.errors import ConfigError


MIN_DURATION_S = 1.0  # a shorter trace is not a drive cycle (ADVISOR's are sampled at 1 s)
MAX_DURATION_S = 100_000.0  # nor is one of over 27 hours (the simulation and the DP hold every step: 1e9 s asked for 149 GiB)
MAX_SPEED_MPS = 150.0  # 540 km/h: beyond any road vehicle (1e300 m/s overflowed the road load)

REGISTRY = {
    "FTP75": ("ftp75.csv", "EPA FTP-75 built from ADVISOR CYC_UDDS (bags 1-2 + bag 1), no soak"),
    "FTP75_SOAK": ("ftp75_with_soak_advisor.csv", "ADVISOR CYC_FTP.m, with the 10-min soak"),
    "UDDS": ("udds.csv", "ADVISOR CYC_UDDS: EPA Urban Dynamometer Driving Schedule"),
    "HWFET": ("hwfet.csv", "ADVISOR CYC_HWFET: EPA highway fuel economy test"),
    "US06": ("us06.csv", "ADVISOR CYC_US06: EPA SFTP US06"),
    "UDDSHDV": ("uddshdv.csv", "ADVISOR CYC_UDDSHDV: heavy-duty UDDS (CFR 40 Part 86 App. I)"),
    "WVUCITY": ("wvucity.csv", "ADVISOR CYC_WVUCITY: West Virginia University city (heavy vehicles)"),
    "WVUSUB": ("wvusub.csv", "ADVISOR CYC_WVUSUB: WVU suburban"),
    "WVUINTER": ("wvuinter.csv", "ADVISOR CYC_WVUINTER: WVU interstate"),
}


@dataclass(frozen=True)
class Cycle:
    """A speed trace over time (SI): ``time_s`` strictly increasing, ``speed_mps`` finite and ≥ 0."""

    name: str
    time_s: np.ndarray
    speed_mps: np.ndarray
    source: str = ""
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        validate_trace(self.time_s, self.speed_mps, self.name)

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def distance_m(self) -> float:
        """Trapezoidal distance, as PROVENANCE.md computes it."""
        return float(np.trapezoid(self.speed_mps, self.time_s))

    def speed_at(self, t_s) -> np.ndarray:
        return np.interp(t_s, self.time_s, self.speed_mps)

    def acceleration_at(self, t_s) -> np.ndarray:
        """Piecewise-constant acceleration of the linear interpolant (forward difference)."""
        t = np.asarray(t_s, dtype=float)
        i = np.clip(np.searchsorted(self.time_s, t, side="right") - 1, 0, len(self.time_s) - 2)
        return (self.speed_mps[i + 1] - self.speed_mps[i]) / (self.time_s[i + 1] - self.time_s[i])

    def truncated(self, end_s: float) -> "Cycle":
        """The cycle up to ``end_s`` (at least two points)."""
        keep = self.time_s <= end_s
        if keep.sum() < 2:
            raise ConfigError(f"cycle {self.name}: end time {end_s} s leaves fewer than 2 points")
        return Cycle(f"{self.name}[0:{end_s:g}s]", self.time_s[keep], self.speed_mps[keep], self.source)


def validate_trace(time_s, speed_mps, name: str = "cycle") -> None:
    t = np.asarray(time_s, dtype=float)
    v = np.asarray(speed_mps, dtype=float)
    if t.ndim != 1 or v.shape != t.shape:
        raise ConfigError(f"{name}: time_s and speed_mps must be 1-D of equal length, got {t.shape} and {v.shape}")
    if len(t) < 2:
        raise ConfigError(f"{name}: needs at least 2 points, got {len(t)}")
    if not (np.isfinite(t).all() and np.isfinite(v).all()):
        raise ConfigError(f"{name}: time_s and speed_mps must be finite numbers (found NaN or inf)")
    if t[0] < 0:
        raise ConfigError(f"{name}: time_s must start at 0 or later, got {t[0]:g}")
    steps = np.diff(t)
    if (steps <= 0).any():
        i = int(np.argmax(steps <= 0))
        raise ConfigError(f"{name}: time_s must be strictly increasing; row {i + 2} ({t[i + 1]}) follows {t[i]}")
    if t[-1] - t[0] < MIN_DURATION_S:
        raise ConfigError(
            f"{name}: lasts {t[-1] - t[0]:g} s, too short to judge fuel or cycle following (at least {MIN_DURATION_S:g} s)"
        )
    if t[-1] - t[0] > MAX_DURATION_S:
        raise ConfigError(f"{name}: lasts {t[-1] - t[0]:g} s: at most {MAX_DURATION_S:g} s")
    if (v < 0).any():
        i = int(np.argmax(v < 0))
        raise ConfigError(f"{name}: speed_mps must be >= 0; row {i + 1} has {v[i]}")
    if (v > MAX_SPEED_MPS).any():
        i = int(np.argmax(v > MAX_SPEED_MPS))
        raise ConfigError(f"{name}: speed_mps must be <= {MAX_SPEED_MPS:g} (540 km/h); row {i + 1} has {v[i]:g}")


def names() -> list[str]:
    return sorted(REGISTRY)


def closest(name: str, choices: list[str]) -> str:
    match = difflib.get_close_matches(name.upper(), [c.upper() for c in choices], n=1, cutoff=0.0)
    return next(c for c in choices if c.upper() == match[0]) if match else choices[0]


def repeated(names) -> list[str]:
    """The names of a cycle list that name one cycle with another (a shipped name in any case:
    ``FTP75,ftp75``; a file as written), sorted."""
    keys = [n.upper() if n.upper() in REGISTRY else n for n in names]
    return sorted({n for n, k in zip(names, keys) if keys.count(k) > 1})


def check_distinct(names, option: str = "--cycles") -> None:
    """Refuse a cycle list that names a cycle twice (:func:`repeated`)."""
    twice = repeated(names)
    if twice:
        raise ConfigError(f"{option} {','.join(names)}: {', '.join(twice)} given twice; give each cycle once")


def load(name_or_path: str | Path) -> Cycle:
    """A shipped cycle by name (case-insensitive), or a CSV file with columns ``time_s,speed_mps``."""
    text = str(name_or_path)
    key = text.upper()
    if key in REGISTRY:
        filename, source = REGISTRY[key]
        with resources.files("splitsearch.data").joinpath("cycles").joinpath(filename).open("r") as fh:
            return _parse_csv(fh.read(), key, source)
    path = Path(text)
    if path.suffix.lower() == ".csv" or path.exists():
        return _parse_csv(read_text(path, "cycle file"), path.stem, f"user file {path}")
    raise ConfigError(
        f"unknown cycle {text!r}; shipped cycles are {', '.join(names())} "
        f"(closest: {closest(text, names())}), or give a CSV path with columns time_s,speed_mps"
    )


def _parse_csv(text: str, name: str, source: str) -> Cycle:
    lines = [line.strip() for line in text.splitlines() if line.strip() and not line.startswith("#")]
    if not lines:
        raise ConfigError(f"cycle {name}: file is empty")
    header = [h.strip() for h in lines[0].split(",")]
    if "time_s" not in header or "speed_mps" not in header:
        raise ConfigError(f"cycle {name}: header must name columns time_s and speed_mps, got {','.join(header)}")
    twice = sorted({h for h in header if header.count(h) > 1})
    if twice:  # which of two speed columns is meant cannot be told
        raise ConfigError(f"cycle {name}: header names {', '.join(twice)} more than once: {','.join(header)}")
    it, iv = header.index("time_s"), header.index("speed_mps")
    t, v = [], []
    for row_number, line in enumerate(lines[1:], start=2):
        cells = line.split(",")
        if len(cells) != len(header):  # a ragged row: its numbers cannot be trusted to be in the named columns
            raise ConfigError(f"cycle {name}: row {row_number} has {len(cells)} fields, the header {len(header)}: {line!r}")
        try:
            t.append(float(cells[it]))
            v.append(float(cells[iv]))
        except (ValueError, IndexError):
            raise ConfigError(f"cycle {name}: row {row_number} is not two numbers: {line!r}") from None
    return Cycle(name, np.array(t), np.array(v), source)
