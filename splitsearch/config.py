"""Validated configuration files (TOML -> typed pydantic models; unknown keys rejected).

Every error becomes one :class:`ConfigError` line naming the file, the field, the value and
what is allowed: ``configs/default.toml: [run.jobs] 0: Input should be greater than or equal to 1``.
"""

from __future__ import annotations

import math

import difflib
import re
import tomllib
from pathlib import Path
from typing import TypeVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator
from typing_extensions import Annotated

from splitsearch.errors import ConfigError

M = TypeVar("M", bound=BaseModel)


Number = Annotated[float, Field(strict=True)]  # a TOML number (an int is taken as a float; text and booleans are refused, not read)


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


MAX_GRID_POINTS = 1e9  # beyond any memory; the memory guard (splitsearch.memory) refuses far smaller grids


class Grid(Strict):
    """An inclusive grid start:step:stop (like MATLAB's 1000:50:3000)."""

    start: float
    stop: float
    step: float = Field(gt=0)

    @model_validator(mode="after")
    def _ordered(self):
        if not self.start <= self.stop:
            raise ValueError(f"empty grid: start {self.start} > stop {self.stop}")
        if self.stop > self.start and self.step > (self.stop - self.start) * (1 + 1e-12):
            raise ValueError(
                f"step {self.step} exceeds the range {self.start}..{self.stop}: the grid would hold only its start "
                f"(or overshoot stop); use a step <= {self.stop - self.start:g}"
            )
        if (self.stop - self.start) / self.step > MAX_GRID_POINTS:
            raise ValueError(f"step {self.step} makes more than {MAX_GRID_POINTS:.0e} points over {self.start}..{self.stop}")
        return self

    @property
    def count(self) -> int:
        """Number of grid points (the last one never beyond ``stop``)."""
        return int(np.floor((self.stop - self.start) / self.step + 1e-9)) + 1

    def values(self) -> np.ndarray:
        """start, start + step, ... up to ``stop`` (included when the range is a multiple of the step; never beyond it)."""
        return self.start + self.step * np.arange(self.count)


_BOUNDS = (
    (re.compile(r"Input should be greater than or equal to (\S+)"), r"must be >= \1"),
    (re.compile(r"Input should be greater than (\S+)"), r"must be > \1"),
    (re.compile(r"Input should be less than or equal to (\S+)"), r"must be <= \1"),
    (re.compile(r"Input should be less than (\S+)"), r"must be < \1"),
    (re.compile(r"^Value error, "), ""),
)


def format_validation_error(source: str, exc: ValidationError, model: type[BaseModel] | None = None) -> str:
    """One line: ``source: [section.key] value: what is allowed``."""
    errors = exc.errors()
    err = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
    loc = ".".join(str(p) for p in err["loc"] if not str(p).startswith("("))  # "(list)", "(grid)": a tagged union's branch, not a key
    value = err.get("input")
    if not loc:  # a check of the whole file: its message names the section
        message = err["msg"]
        for pattern, replacement in _BOUNDS:
            message = pattern.sub(replacement, message)
        return f"{source}: {message}"
    if err["type"] == "extra_forbidden":
        allowed = _fields_at(model, err["loc"][:-1]) if model is not None else []
        close = difflib.get_close_matches(str(err["loc"][-1]), allowed, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else (f"; allowed: {', '.join(allowed)}" if allowed else "")
        return f"{source}: [{loc}] unknown key{hint}"
    if err["type"] == "missing":
        return f"{source}: [{loc}] is required"
    message = err["msg"]
    for pattern, replacement in _BOUNDS:
        message = pattern.sub(replacement, message)
    if isinstance(value, dict):  # a section-level check: the message names the values
        return f"{source}: [{loc}] {message}"
    return f"{source}: [{loc}] {value!r}: {message}"


def _fields_at(model: type[BaseModel], loc: tuple) -> list[str]:
    for part in loc:
        field = model.model_fields.get(str(part))
        annotation = getattr(field, "annotation", None)
        if not (isinstance(annotation, type) and issubclass(annotation, BaseModel)):
            return []
        model = annotation
    return list(model.model_fields)


def read_text(path: Path, kind: str = "file") -> str:
    """A UTF-8 text file's contents; a missing, unreadable or non-UTF-8 file is a :class:`ConfigError`."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{kind} {str(path)!r} is a folder, not a file")
    if not path.is_file():
        raise ConfigError(f"{kind} {str(path)!r} not found")
    try:
        return path.read_text(encoding="utf-8-sig")  # a leading byte-order mark (some Windows editors write one) is not content
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{kind} {str(path)!r} is not UTF-8 text (byte {exc.start}: {exc.reason})") from None
    except OSError as exc:
        raise ConfigError(f"{kind} {str(path)!r} cannot be read: {exc.strerror or exc}") from None


def load_model(path: Path, model: type[M]) -> M:
    """Read a TOML file into ``model``; raise :class:`ConfigError` with one clear line."""
    path = Path(path)
    text = read_text(path, "config file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(str(path), exc, model) + _looks_like(data, exc)) from None


FILE_KINDS = (  # a file's top-level sections, and what it then is: named when it is given to the wrong option
    ({"run", "search"}, "a main-job config (`splitsearch run --config FILE`)"),
    ({"sweep", "designs", "ratings", "ratios"}, "a sweep config (`splitsearch sweep --config FILE`)"),
    ({"vehicle", "engine", "mg1", "mg2", "battery", "design", "controller", "driver", "simulation", "sdp", "ecms"}, "a vehicle file (`--vehicle FILE`)"),
    ({"drivability", "mechanical_point", "sizing", "gear_ratios", "mg1_power_kw", "mg2_power_kw"},
     "screening criteria (`splitsearch screen --config FILE`)"),
)


def _looks_like(data: dict, exc: ValidationError) -> str:
    """For an unknown top-level section, what the file looks like instead (the kind of
    :data:`FILE_KINDS` that has that section and most of the file's), e.g. a main-job config given
    to ``sweep``; else ''."""
    unknown = [e["loc"][0] for e in exc.errors() if e["type"] == "extra_forbidden" and len(e["loc"]) == 1]
    if not unknown or not isinstance(data, dict):
        return ""
    kinds = [(len(keys & set(data)), text) for keys, text in FILE_KINDS if unknown[0] in keys]
    return f" (this file looks like {max(kinds)[1]})" if kinds else ""


MAX_GEAR_RATIO = 10.0  # beyond any practical simple PG (the thesis's designs use 1.6-2.6)
GEAR_RATIO_RULE = f"> 1, finite and <= {MAX_GEAR_RATIO:g} (K = R/S: a simple PG's ring is larger than its sun, and no practical one is over {MAX_GEAR_RATIO:g} times)"


def gear_ratio_ok(k) -> bool:
    """Whether ``k`` is a valid PG ratio K = R/S (Eq. 5.13): a finite number > 1 (:data:`GEAR_RATIO_RULE`)."""
    try:
        value = float(k)
    except (TypeError, ValueError):
        return False
    return math.isfinite(value) and 1.0 < value <= MAX_GEAR_RATIO



RATIOS_FOR_RULE = "a design with more PGs than gear ratios given uses the last one for the rest"


def ratios_for(ratios, n_pgs: int) -> list[float]:
    """The gear ratios K of an ``n_pgs``-PG design from a list of them (:data:`RATIOS_FOR_RULE`):
    the list's first ``n_pgs`` entries, its last entry repeated for PGs beyond it (the thesis's
    K = 2 is one ratio for every PG). The one rule wherever a ratio list meets a design: the
    screening stages, ``show``, and every powertrain built from a vehicle file (estimate, simulate, ddp)."""
    values = [float(k) for k in ratios]
    if not values:
        raise ValueError("ratios_for: no gear ratio given")
    return (values + values[-1:] * max(0, n_pgs - len(values)))[:n_pgs]
