"""A reproducible random sample of the search population for ``benchmarks/estimate_vs_ddp.py``.

The estimator exists to rank a search population, so its accuracy is judged on one: designs drawn
at random (``numpy.random.default_rng(SEED)``, a permutation of each space, walked in order) from

* the two-PG designs that pass the rank stage (``splitsearch.screen.rank.check_code``; the
  enumeration of ``splitsearch.design.space.enumerate_designs``), single-mode, K = 2/2; and
* the three-PG power-split designs (``splitsearch.design.space_table.design_tables(3)``, rank
  passed), single-mode, K = 2/2/2,

each kept if the estimator can model it (MG1 and MG2 can hold the engine speed and follow the
cycle: rows 0-1 of Eq. 3.4 solvable in their torques, the estimator's own precondition) and the
drivability stage sizes it (``splitsearch.screen.drivability.check_and_size`` with
``configs/screening.toml``: the thesis launch, MG1 = MG2 up to 300 kW, the battery by the
``carry-mg-power`` rule), at that required rating rounded up to 5 kW (the main job's
``rating_step_kw``): the sizes the search itself would benchmark the design at. The walk stops
when ``N_TWO_PG`` and ``N_THREE_PG`` designs are kept; the skipped ones are counted with their
reason. The sample is cached as ``OUT/sample_<seed>.json``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from splitsearch.design.space import enumerate_designs
from splitsearch.design.space_table import design_tables
from splitsearch.errors import SplitsearchError
from splitsearch.powertrain.step import StepModel
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config
from splitsearch.screen.criteria import load_criteria
from splitsearch.screen.drivability import check_and_size
from splitsearch.screen.rank import check_code
from splitsearch.study.sweep import apply_overrides

SEED = 20261214
N_TWO_PG = 14
N_THREE_PG = 8
RATING_STEP_KW = 5.0
CRITERIA = "configs/screening.toml"
VEHICLE = "configs/hmmwv.toml"


def _modelled(code: str, ratios: list[float]) -> str:
    """'' if the estimator can model the single-mode design at ``ratios``, else why not."""
    config = apply_overrides(load_vehicle_config(Path(VEHICLE)), None, None, 60.0, 60.0)
    config = config.model_copy(update={"design": config.design.model_copy(update={"gear_ratios": list(ratios)})})
    try:
        pt = build_powertrain(config, code, None)
    except SplitsearchError as exc:
        return f"cannot build: {exc}"
    return "" if all(StepModel(pt, m).solvable(2, 3) for m in pt.modes) else "MG1/MG2 cannot hold the engine speed (not modelled)"


def _walk(codes: list[str], ratios: list[float], n: int, rng, group: str, criteria, skipped: dict, rank_check) -> list[dict]:
    kept = []
    for i in rng.permutation(len(codes)):
        if len(kept) >= n:
            break
        code = codes[int(i)]
        if rank_check is not None and not rank_check(code):
            skipped["rank"] = skipped.get("rank", 0) + 1
            continue
        why = _modelled(code, ratios)
        if why:
            skipped[why.split(":")[0]] = skipped.get(why.split(":")[0], 0) + 1
            continue
        c = criteria.model_copy(update={"gear_ratios": list(ratios)})
        verdict = check_and_size(code, c)
        kw = verdict.get("required_mg_kw", math.inf)
        if not math.isfinite(kw):
            skipped["drivability (fails at the cap)"] = skipped.get("drivability (fails at the cap)", 0) + 1
            continue
        kw = RATING_STEP_KW * math.ceil(kw / RATING_STEP_KW - 1e-9)
        kept.append({"group": group, "name": code, "design": code, "mode2": None, "mg1_kw": kw, "mg2_kw": kw, "k": list(ratios),
                     "required_mg_kw": float(verdict["required_mg_kw"])})
        print(f"  sample {group}: {code} sized {verdict['required_mg_kw']:g} kW -> {kw:g} kW", flush=True)
    return kept


def random_points(out: Path, seed: int = SEED) -> list[dict]:
    """The sample (module docstring), from ``OUT/sample_<seed>.json`` when there."""
    path = out / f"sample_{seed}.json"
    if path.is_file():
        return json.loads(path.read_text())["points"]
    rng = np.random.default_rng(seed)
    criteria = load_criteria(Path(CRITERIA))
    skipped2, skipped3 = {}, {}
    two = enumerate_designs(2)["design"].tolist()
    points = _walk(two, [2.0, 2.0], N_TWO_PG, rng, "random_two_pg", criteria, skipped2, lambda c: bool(check_code(c)["passed"]))
    _, rank3, _ = design_tables(3)
    three = rank3.loc[rank3["passed"].astype(bool), "design"].tolist()
    points += _walk(three, [2.0, 2.0, 2.0], N_THREE_PG, rng, "random_three_pg", criteria, skipped3, None)
    out.mkdir(parents=True, exist_ok=True)
    record = {"seed": seed, "two_pg_space": len(two), "three_pg_power_split": len(three), "skipped_two_pg": skipped2,
              "skipped_three_pg": skipped3, "points": points}
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(record, indent=1))
    tmp.replace(path)
    print(f"sample (seed {seed}): {len(points)} points; skipped two-PG {skipped2}, three-PG {skipped3}", flush=True)
    return points
