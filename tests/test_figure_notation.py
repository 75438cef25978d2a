"""What the figures and the report say (issue 28, items 16 and 17): the paper's symbols in
mathtext, one unit for the impulse per travelled distance (Ns) in text, JSON and
figures, one line style for the fitted cube, readable tables instead of reprs, and
report.png over the run itself (t from 0) with a brake panel of named states."""

from __future__ import annotations

import importlib
import json
import os
import re

import numpy as np
import pytest

from robbit.cli import main

_PLOTTERS = ("analysis.figures.maps", "analysis.figures.fig3", "analysis.figures.fig5b", "analysis.figures.fig7",
             "analysis.figures.box_maps", "hil.plots", "hil.run_report_plots")

# a symbol the paper writes, spelt as plain text (outside $...$)
_PLAIN_SYMBOL = re.compile(r"phi_|dzeta|zeta|E_TO|lambda|\beps\b|T_Nm|\|l\||\bT\*|\bmu\b")


@pytest.fixture
def drawn(monkeypatch):
    """Every figure the plotters save, kept: {file name: matplotlib Figure}."""
    import atomic_io

    figs = {}

    def keep(fig, path, **kw):
        figs[os.path.basename(os.fspath(path))] = fig
        return atomic_io.savefig_atomic(fig, path, **kw)
    for name in _PLOTTERS:
        monkeypatch.setattr(importlib.import_module(name), "savefig_atomic", keep)
    return figs


def _texts(fig):
    """Every text of a figure: titles, axis and colour-bar labels, legends, notes."""
    out = [t.get_text() for t in fig.texts]
    for ax in fig.axes:
        out += [ax.get_title(loc) for loc in ("left", "center", "right")] + [ax.get_xlabel(), ax.get_ylabel()]
        out += [t.get_text() for t in ax.texts]
        if ax.get_legend() is not None:
            out += [t.get_text() for t in ax.get_legend().get_texts()]
    return [t for t in out if t]


def _plain_symbols(fig):
    return [t for t in _texts(fig) if _PLAIN_SYMBOL.search(re.sub(r"\$[^$]*\$", "", t))]


def _line(fig, words):
    (line,) = [ln for ax in fig.axes for ln in ax.get_lines() if words in str(ln.get_label())]
    return line


@pytest.fixture(scope="module")
def grid():
    from analysis import figures

    return figures.compute(grid=6, n_cycles=20, quiet=True)


def test_figures_print_tables_not_reprs_and_write_symbols_as_the_paper(grid, drawn, tmp_path, capsys):
    from analysis import figures

    figures.make_all(str(tmp_path), res=dict(grid), n_sub=2, duration_s=1.0)
    err = capsys.readouterr().err
    assert "{" not in err and "np.float64" not in err and "[{" not in err, err
    assert "share > mu" in err and "E_TO [J]" in err and "speed to 1 m [m/s]" in err  # tables with units
    assert re.search(r"^ +1 +-?\d", err, re.M), err  # a row of Fig. 5b type 1
    for name in ("fig4a_torque.png", "fig4b_impulse.png", "fig5a_stability.png", "fig5b_trajectory_types.png",
                 "fig7_reduced_speed_vs_impulse.png"):
        assert not _plain_symbols(drawn[name]), (name, _plain_symbols(drawn[name]))
    a = drawn["fig4a_torque.png"].axes[0]
    assert "$T$ [Nm]" in a.get_title() and "T_Nm" not in a.get_title()
    assert a.get_xlabel() == r"take-off angle $\phi_{TO}$ [rad]" and a.get_ylabel() == "take-off energy $E_{TO}$ [J]"
    assert r"$d\zeta_{\mathrm{lim}}$ [Nms]" in drawn["fig4b_impulse.png"].axes[0].get_title()
    assert r"$|\lambda|_{\max}$" in drawn["fig5a_stability.png"].axes[1].get_ylabel()  # its colour bar


def _cube_points():
    from analysis import cube

    u = np.linspace(0.1, 1.0, 30)
    return {"mean_speed_m_per_s": u, "impulse_per_distance_Ns": cube.cube_impulse_per_distance_Ns(u, 0.9) * 1.05,
            "max_abs_eig": np.linspace(0.3, 0.9, 30)}


def test_the_fitted_cube_is_one_line_style_in_fig7_and_fig12(drawn, tmp_path):
    from analysis.figures.fig7 import fig7
    from hil.plots import plot_speed_vs_impulse

    eps = fig7(_cube_points(), str(tmp_path / "fig7.png"))["epsilon_fit"]
    runs = [{"mean_speed_m_per_s": 0.3 + 0.1 * i, "impulse_per_distance_Ns": 0.5, "motor_torque_Nm": 0.1 * i}
            for i in range(1, 4)]
    plot_speed_vs_impulse(runs, str(tmp_path / "fig12.png"), eps, "grid")
    f7, f12 = drawn["fig7.png"], drawn["fig12.png"]
    for words in ("fitted", r"$\epsilon$ = 0.00", r"$\epsilon$ = 0.87"):
        a, b = _line(f7, words), _line(f12, words)
        assert (a.get_linestyle(), a.get_color(), a.get_label()) == (b.get_linestyle(), b.get_color(),
                                                                     b.get_label()), words
    assert _line(f12, "fitted").get_linestyle() == "-"  # the paper's Fig. 12: the fit is the solid red line
    for f in (f7, f12):
        assert not _plain_symbols(f), _plain_symbols(f)
        assert f.axes[0].get_xlabel() == r"impulse per travelled distance $d\zeta / x$ [Ns]"


def test_fig3_and_box_maps_write_the_controls_as_the_paper(drawn, tmp_path):
    from analysis.figures.box_maps import box_maps
    from analysis.figures.fig3 import fig3

    from analysis.sweep.trajectory import fig3_shapes

    tr = {"x_m": np.linspace(0, 1, 5), "y_m": np.full(5, 0.1)}
    fig3([(label, tr) for label, _ in fig3_shapes()], str(tmp_path / "fig3.png"), 0.38, 0.052)
    ax = drawn["fig3.png"].axes[0]
    assert ax.get_title() == r"Fig. 3: CoM paths, $T$ = 0.38 Nm, $d\zeta_{\mathrm{lim}}$ = 0.052 Nms"
    assert [t.get_text() for t in ax.get_legend().get_texts()][:2] == [
        "disc $R$=0.2 m, $a$=$R$/2", r"ellipse 0.75$R$ $\times$ 0.25$R$"]
    arrays = {"T_Nm": [0.1, 0.2, 0.1, 0.2], "dzeta_lim_Nms": [0.04, 0.04, 0.07, 0.07],
              "mean_speed_m_per_s": [0.1, 0.2, 0.3, 0.4], "impulse_per_distance_Ns": [1.0, 0.9, 0.8, 0.7]}
    box_maps(arrays, 2, str(tmp_path / "box.png"))
    assert not _plain_symbols(drawn["box.png"]), _plain_symbols(drawn["box.png"])


def test_impulse_per_distance_has_one_unit_in_text_json_and_figures(hil_run_folder, drawn, tmp_path, capsys):
    out = tmp_path / "rep"
    try:
        assert main(["report", hil_run_folder, "--distance-m", "0.5", "--out", str(out)]) == 0
    finally:
        os.remove(os.path.join(hil_run_folder, "measured.json"))
    (line,) = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("Fig. 12 point")]
    assert "per m" not in line and re.search(r"impulse per travelled distance \d+\.\d+ Ns ", line), line
    from analysis.notation import IPD_KEY, IPD_UNIT

    point = json.loads((out / "report.json").read_text())["experiment_point"]
    assert IPD_UNIT == "Ns" and IPD_KEY == "impulse_per_distance_Ns" and IPD_KEY in point
    assert ("%.4f %s" % (point[IPD_KEY], IPD_UNIT)) in line
    assert drawn["fig12_point.png"].axes[0].get_xlabel().endswith("[%s]" % IPD_UNIT)


def test_report_png_shows_the_run_from_t_0_and_the_brake_as_states(hil_run_folder, drawn, tmp_path):
    from hil.run_report import RunFolder
    from hil.run_report_plots import plot_report

    run = RunFolder(hil_run_folder)
    frames, _ = run.brake_frames()
    # the pre-flight engage test of a lab or rig run, before the controller's first tick
    preflight = [{"t_s": -11.0 + 0.5 * i, "dir": "board->host", "type": kind, "seq": i,
                  "fields": "of ENGAGE, board 0 us"} for i, kind in enumerate(("ACK", "IN_PLACE", "ACK", "IN_PLACE"))]
    plot_report(run, preflight + frames, str(tmp_path / "report.png"))
    fig = drawn["report.png"]
    brake = fig.axes[3]
    lo, hi = brake.get_xlim()
    assert lo == 0.0 and hi == pytest.approx(run.ticks["t_s"][-1])
    assert [t.get_text() for t in brake.get_yticklabels()] == ["released", "engaged"]
    assert brake.get_ylabel() == "brake block"
    assert any("pre-flight: 4 frames at -11.0..-9.5 s" in t for t in _texts(fig))
    assert not _plain_symbols(fig), _plain_symbols(fig)
