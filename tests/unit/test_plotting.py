"""The engine-map plot: operating points outside the map's speed range are marked as such (the model
extrapolates there), and points at the map's edge speeds are drawn whole (newcomer probe)."""

from pathlib import Path

import numpy as np

import splitsearch.plotting as plotting
from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config

ROOT = Path(__file__).resolve().parents[2]


def test_engine_map_marks_points_off_the_map_and_shows_edge_points_whole(tmp_path, monkeypatch):
    engine = build_powertrain(load_vehicle_config(ROOT / "configs/hmmwv.toml"), "C0 0C S0 RS").engine
    figures = []
    monkeypatch.setattr(plotting, "_save", lambda fig, path: figures.append(fig) or path)
    inside = np.full(10, engine.min_speed_radps)  # at the map's lowest speed
    below = np.full(3, 0.8 * engine.min_speed_radps)
    plotting.plot_engine_map(engine, np.concatenate([inside, below]), np.full(13, 200.0), np.ones(13, bool), tmp_path / "m.png")
    ax = figures[0].axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("outside the map" in t and "(3 samples)" in t for t in labels), labels
    lo, hi = ax.get_xlim()
    assert lo < 0.8 * engine.min_speed_radps * plotting.RPM_PER_RADPS and hi > engine.max_speed_radps * plotting.RPM_PER_RADPS
    assert engine.name.startswith("FC_CI119x") and "FC_CI119 torque-scaled ×1.49" in ax.get_title()  # not "FC_CI119x1.4882"

    figures.clear()
    plotting.plot_engine_map(engine, inside, np.full(10, 200.0), np.ones(10, bool), tmp_path / "m2.png")
    ax = figures[0].axes[0]
    assert not any("outside" in t.get_text() for t in ax.get_legend().get_texts())
    assert ax.get_xlim()[0] < engine.min_speed_radps * plotting.RPM_PER_RADPS  # the edge points not cut in half


def _sweep_table(k1s, k2s, infeasible=()):
    import pandas as pd

    rows = []
    for k1 in k1s:
        for k2 in k2s:
            bad = (k1, k2) in infeasible
            rows.append({"design_name": "PT1", "design": "C0 0C S0 RS", "mode2": "", "cycle": "FTP75", "mg1_kw": 30.0, "mg2_kw": 30.0,
                         "k1": k1, "k2": k2, "status": "infeasible" if bad else "ok", "soc_corrected_mpg": float("nan") if bad else 20 + k1 + k2,
                         "binding_constraint": "mg2_speed" if bad else ""})
    return pd.DataFrame(rows)


def test_contours_only_over_grids_of_three_by_three_and_legend_only_for_markers_shown(tmp_path, monkeypatch):
    """Newcomer probe: a 2 x 2 sweep was drawn as smooth filled contours, and the legend listed
    infeasible markers where there were none."""
    from matplotlib.contour import ContourSet
    from matplotlib.figure import Figure

    import splitsearch.study.sweep_report as sweep_report

    for k1s, k2s, infeasible, filled in (([1.6, 2.0], [2.0, 2.4], (), False), ([1.6, 2.0, 2.4], [2.0, 2.4, 2.8], ((2.4, 2.8),), True)):
        figures = []
        monkeypatch.setattr(Figure, "savefig", lambda fig, path, **kw: figures.append(fig) or Path(path).write_bytes(b""))
        sweep_report.plot_contours(_sweep_table(k1s, k2s, infeasible), tmp_path)
        ax = figures[0].axes[0]
        assert any(isinstance(c, ContourSet) for c in ax.collections) == filled
        labels = [t.get_text() for t in figures[0].legends[0].get_texts()]
        assert any("physics" in t for t in labels) == bool(infeasible) and not any("grid/path" in t for t in labels)


def test_funnel_says_how_many_pass_with_sized_machines(tmp_path, monkeypatch):
    """Newcomer probe: the funnel showed drivability 0 / 4 and nothing of the sizing that lets all
    four pass (the main job's own line says it)."""
    import splitsearch.study.plots as plots
    from splitsearch.study.pipeline import funnel_rows

    figures = []
    monkeypatch.setattr(plots, "_save", lambda fig, path: figures.append(fig) or path)
    summary = {"enumerate": {"total_found": 1164}, "rank": {"in": 1164, "passed": 504, "from": "enumerate"},
               "drivability": {"in": 4, "passed": 0, "from": "rank", "sized": 4, "sized_kw": [45.0, 68.0]}}
    plots.plot_funnel(funnel_rows(summary), tmp_path / "f.png")
    texts = [t.get_text() for t in figures[0].axes[0].texts]
    assert "0 / 4;  4 with sized MGs (45-68 kW)" in texts and "504 / 1164" in texts
