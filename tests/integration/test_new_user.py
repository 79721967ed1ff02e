"""What a new user meets (issue 10): default run folders, help texts, show --mode2, file modes."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pandas as pd
import pytest
import typer

from splitsearch.cli import app, main
from splitsearch.powertrain import cycles
from splitsearch.study import report

REPO = Path(__file__).resolve().parents[2]


def _default(command: str, name: str):
    cmd = typer.main.get_command(app).commands[command]
    return next(p.default for p in cmd.params if p.name == name)


def test_simulate_and_ddp_never_write_into_the_main_jobs_folder_by_default():
    main_job = _default("screen", "run")
    assert Path(_default("ddp", "run")) == Path("results/ddp") != Path(main_job)
    assert Path(_default("simulate", "run")) == Path("results/simulate") != Path(main_job)


def test_simulate_without_run_writes_results_simulate(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code = main(["simulate", "--vehicle", str(REPO / "configs/prius_ths.toml"), "--cycle", "UDDS", "--end", "3", "--no-plots"])
    capsys.readouterr()
    assert code == 0
    assert (tmp_path / "results/simulate/simulate.json").is_file() and not (tmp_path / "results/default").exists()


def test_help_names_every_command_and_lists_choices(capsys):
    assert main(["--help"]) == 0
    top = capsys.readouterr().out
    assert "simulate" in top and "ddp" in top and "(show)" in top and "Exit codes" in top
    assert main(["run", "--help"]) == 0
    run_help = capsys.readouterr().out
    assert "splitsearch simulate" in run_help and "splitsearch ddp" in run_help
    assert main(["ddp", "--help"]) == 0
    ddp_help = capsys.readouterr().out
    assert "<optimal|thesis>" in ddp_help and "<next_speed|torque_grid>" in ddp_help.replace("│", "").replace(" ", "").replace("\n", "") or \
        "next_speed|torque_gr" in ddp_help
    assert "<interpolate|hard|pena" in ddp_help
    assert "FTP75_SOAK" in ddp_help.replace("\n", "").replace("│", "").replace(" ", "")
    for command in ([], ["ddp"], ["simulate"], ["show"], ["screen"], ["run"], ["sweep"], ["compare"], ["modes"], ["enumerate"]):
        assert main([*command, "--help"]) == 0
        text = capsys.readouterr().out
        assert "<bool>" not in text, command  # no flag, --help included, shows a type
        assert "Show this message" in text
    assert "FTP75_SOAK" in cycles.names()


def test_help_paragraphs_are_rewrapped(capsys):
    assert main(["ddp", "--help"]) == 0
    text = capsys.readouterr().out
    assert "solve_s), RUN/ddp_trajectory.parquet" in text.replace("\n ", " ").replace("  ", " ")
    lines = [line.strip() for line in text.splitlines()]
    assert not any(line.startswith("RUN/ddp_trajectory.parquet") for line in lines)  # no hard break kept from the docstring


def test_show_mode2_prints_both_modes(capsys):
    assert main(["show", "C0 0C S0 RS", "--mode2", "C0 0C SR RS"]) == 0
    out = capsys.readouterr().out
    assert "mode 1: design      C0 0C S0 RS" in out and "mode 2: design      C0 0C SR RS" in out
    assert out.count("mechanical point, MG2 at standstill") == 2 and "= 1/2" in out


@pytest.mark.parametrize("mask", [0o022, 0o002, 0o077])
def test_output_files_follow_the_umask(tmp_path, mask):
    old = os.umask(mask)
    try:
        frame = pd.DataFrame({"design_id": ["a"], "passed": [True]})
        report.write_table(frame, tmp_path / "single", "t")
        report.update_summary(tmp_path / "single", "x", {"a": 1})
        with report.Generation(tmp_path / "gen") as gen:
            gen.write_table(frame, "t")
            gen.update_summary("x", {"a": 1})
        files = [tmp_path / "single/t.csv", tmp_path / "single/t.parquet", tmp_path / "single/summary.json",
                 tmp_path / "gen/t.csv", tmp_path / "gen/summary.json"]
        for path in files:
            assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask, path
    finally:
        os.umask(old)


def test_show_plot_draws_mechanical_points_as_its_legend_says(tmp_path, monkeypatch, capsys):
    """Each mode's mechanical points in a style and colour of their own, named in the legend (newcomer
    probe: "dotted" and "dash-dot" in the axis label could not be told apart where they coincide);
    a grounded node is named with its PG."""
    from splitsearch.study import plots

    figures = []
    monkeypatch.setattr(plots, "_save", lambda fig, path: figures.append(fig) or path)
    assert main(["show", "C0 0C S0 RS", "--mode2", "C0 0C SR RS", "--plot", "--out", str(tmp_path / "x.png")]) == 0
    capsys.readouterr()
    axes = figures[0].axes
    vertical = [line for ax in axes[2:] for line in ax.get_lines()  # the MG speed/torque/power panels (after the two levers)
                if len(set(line.get_xdata())) == 1 and list(line.get_ydata()) == [0, 1]]  # axvline
    assert vertical and {(line.get_linestyle(), line.get_color()) for line in vertical} == {(":", "k"), ("-.", "0.6")}
    legend = [t.get_text() for t in axes[2].get_legend().get_texts()]
    assert "mechanical point, mode 1" in legend and "mechanical points, mode 2" in legend
    assert "R2 (ground)" in [t.get_text() for t in axes[0].texts]


def test_funnel_names_vehicle_and_criteria(tmp_path, monkeypatch):
    from splitsearch.study import plots

    titles = []
    monkeypatch.setattr(plots, "_save", lambda fig, path: titles.append(fig.axes[0].get_title()) or path)
    plots.plot_funnel([{"stage": "rank", "in": 10, "passed": 5}], tmp_path / "f.png", "vehicle hmmwv.toml, criteria abc")
    assert "hmmwv.toml" in titles[0] and "criteria abc" in titles[0]


def test_simulation_speed_plot_keeps_the_cycle_visible_and_two_mode_runs_show_the_mode(monkeypatch):
    from splitsearch import plotting
    from splitsearch.powertrain.vehicle import build_powertrain, load_vehicle_config
    from splitsearch.sim import simulate

    figures = []
    monkeypatch.setattr(plotting, "_save", lambda fig, path: figures.append(fig) or path)
    pt = build_powertrain(load_vehicle_config(REPO / "configs/hmmwv.toml"), "C0 0C S0 RS", "C0 0C SR RS")
    result = simulate(pt, cycles.load("UDDS").truncated(4))
    plotting.plot_simulation(result, Path("unused"))
    speed_ax = figures[0].axes[0]
    lines = {line.get_label(): line for line in speed_ax.get_lines()}
    cycle, vehicle = lines["cycle UDDS[0:4s]"], lines["vehicle"]
    assert cycle.get_zorder() > vehicle.get_zorder() and cycle.get_linestyle() == "--"  # the cycle drawn over the vehicle
    legend = speed_ax.get_legend()
    assert legend.get_bbox_to_anchor().transformed(speed_ax.transAxes.inverted()).y0 >= 1.0 - 1e-9  # above the axes
    soc_fig = figures[1]
    assert any(ax.get_ylabel() == "mode" for ax in soc_fig.axes)  # two-mode: the mode trace, even before a shift


def test_ddp_plot_of_a_two_mode_run_shows_the_mode(monkeypatch):
    from types import SimpleNamespace

    import numpy as np

    from splitsearch import plotting
    from splitsearch.powertrain.components import Engine

    figures = []
    monkeypatch.setattr(plotting, "_save", lambda fig, path: figures.append(fig) or path)
    n = 6
    frame = pd.DataFrame({"time_s": np.arange(n, dtype=float), "speed_mps": np.linspace(0, 10, n), "soc": 0.6, "throttle": 0.5,
                          "mg1_torque_nm": 0.0, "mode": [1, 1, 1, 2, 2, 2], "fuel_g": 0.1, "engine_speed_radps": 150.0,
                          "engine_torque_nm": 50.0})
    bench = SimpleNamespace(trajectory=SimpleNamespace(frame=frame),
                            summary={"vehicle": "v", "design": "C0 0C S0 RS", "mode2": "C0 0C SR RS", "cycle": "c", "fuel_economy_mpg": 20.0})
    plotting.plot_ddp(bench, SimpleNamespace(engine=Engine.load("FC_CI119")), Path("unused"))
    assert any(ax.get_ylabel() == "mode" for ax in figures[0].axes)
    assert "C0 0C SR RS" in figures[0].axes[0].get_title()


@pytest.mark.parametrize("code, mode2", [("C0 0C S0 RS", "C0 0C SR RS"), ("R0 CC S0 0S", "R0 CC SR 0S"), ("C R S out", None)])
def test_show_plot_labels_do_not_collide(tmp_path, monkeypatch, code, mode2):
    """Lever labels (bounding boxes as drawn) overlap neither each other nor the panels' axis labels."""
    from splitsearch.design.codes import Design
    from splitsearch.study import plots

    captured = {}
    real_save = plots._save

    def keep(fig, path):
        fig.canvas.draw()
        captured["boxes"] = [(t.get_text(), t.get_window_extent()) for ax in fig.axes for t in ax.texts if t.get_text()]
        captured["ylabels"] = [ax.yaxis.label.get_window_extent() for ax in fig.axes if ax.get_ylabel()]
        captured["nodes"] = [ax.transData.transform((x, y)) for ax in fig.axes for line in ax.lines if line.get_marker() == "o"
                             for x, y in zip(line.get_xdata(), line.get_ydata())]
        return real_save(fig, path)

    monkeypatch.setattr(plots, "_save", keep)
    plots.plot_design(Design.parse(code), [2.0, 2.0], tmp_path / "p.png", Design.parse(mode2) if mode2 else None)
    boxes = captured["boxes"]
    assert len(boxes) >= 3
    for i, (a, box_a) in enumerate(boxes):
        for b, box_b in boxes[i + 1:]:
            assert not box_a.overlaps(box_b), (a, b)
        for label in captured["ylabels"]:
            assert not box_a.overlaps(label), a
        assert not [xy for xy in captured["nodes"] if box_a.contains(*xy)], (a, "covers a node of the lever diagram")
