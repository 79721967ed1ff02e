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
