"""Issue 12 item 6: figures a reader can read.

Checked on the matplotlib objects the figure functions return: one quantity per panel with
its unit, legends outside every data area, controllers told apart by the controller
table's colour and line style, titles that name the scenario and cite the paper's figure
only for the paper's own scenario, every format of ``--format``.
"""
import re

import numpy as np
import pytest

from birthsim import paper_report, run, scenario, sim
from birthsim.batch import plots
from birthsim_models import controller_table

SHORT = ["duration=1.5", "settle=0.1", "force.y_on=0.2", "force.x_on=0.6", "force.y_off=1.0",
         "force.x_off=1.4", "force.ramp=0.05", "force.measure=0.2"]
UNIT = re.compile(r"\[([^\[\]]+)\]")
MAGIC = {"png": b"\x89PNG", "svg": b"<?xml", "pdf": b"%PDF"}


@pytest.fixture(scope="module")
def results(lib):
    """Short runs of the disturbance and tracking scenarios, every controller (full rate, in memory)."""
    dist = scenario.load("disturbance", SHORT)
    track = scenario.load("tracking", ["duration=2", "settle=0.5"])
    return {sc.name: {c: sim.simulate(lib, sc, c, progress=False) for c in controller_table.NAMES}
            for sc in (dist, track)}


def _data_axes(fig):
    return [a for a in fig.get_axes() if a.axison and a.lines]


def _legends(fig):
    out = [a.get_legend() for a in fig.get_axes() if a.get_legend() is not None]
    for sub in [fig, *fig.subfigs]:
        out += list(sub.legends)
    return out


def check_readable(fig):
    """Every data panel: a y label of one quantity with its unit, an x label with units (or a grid axis's levels);
    no legend over any data panel."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for a in _data_axes(fig):
        xlabel = a.get_xlabel() or next((b.get_xlabel() for b in a.get_shared_x_axes().get_siblings(a)
                                         if b.get_xlabel()), "")        # a shared time axis is labelled once
        assert len(UNIT.findall(a.get_ylabel())) == 1, (a.get_title(), a.get_ylabel())    # one quantity
        assert UNIT.findall(xlabel) or xlabel.endswith("(level)"), (a.get_title(), xlabel)
    boxes = [a.get_window_extent(renderer) for a in _data_axes(fig)]
    legends = _legends(fig)
    assert legends, "no legend"
    for leg in legends:
        lb = leg.get_window_extent(renderer)
        for a, b in zip(_data_axes(fig), boxes, strict=True):
            assert not lb.overlaps(b), (a.get_title(), [t.get_text() for t in leg.get_texts()])


def check_controllers(fig, names):
    """Each controller's lines carry the table's colour and line style, and its display name in a legend."""
    texts = {t.get_text() for leg in _legends(fig) for t in leg.get_texts()}
    import matplotlib.colors as mc
    pairs = set()
    for n in names:
        c = controller_table.lookup(n)
        assert c.display in texts
        lines = [ln for a in fig.get_axes() for ln in a.lines if ln.get_label() == c.display]
        assert lines, n
        for ln in lines:
            assert mc.same_color(ln.get_color(), c.color) and ln.get_linestyle() == c.linestyle, (n, ln)
        pairs.add((c.color, c.linestyle))
    assert len({p[0] for p in pairs}) == len(names) and len({p[1] for p in pairs}) == len(names)


@pytest.mark.parametrize("name, fn", [("disturbance", paper_report.figure9), ("tracking", paper_report.figure8),
                                      ("disturbance", paper_report.pneumatics)], ids=["fig9", "fig8", "pneumatics"])
def test_run_figures_are_readable_and_written_in_each_format(lib, results, tmp_path, name, fn):
    import matplotlib.pyplot as plt
    fig = fn(lib, results[name], tmp_path / f"{name}.png", close=False)
    check_readable(fig)
    check_controllers(fig, controller_table.NAMES)
    for fmt in paper_report.FORMATS:
        path = tmp_path / f"{name}.{fmt}"
        if fmt != "png":
            paper_report.save(fig, path, close=False)
        assert path.read_bytes()[:len(MAGIC[fmt])] == MAGIC[fmt]
    with pytest.raises(paper_report.FigureFormatError, match="--format jpg is not one of: png, svg, pdf"):
        paper_report.save(fig, tmp_path / f"{name}.jpg")
    plt.close(fig)


def test_fig9_gives_stiffness_and_damping_their_own_panels_and_units(lib, results, tmp_path):
    fig = paper_report.figure9(lib, results["disturbance"], tmp_path / "f.png", close=False)
    ylabels = [a.get_ylabel() for a in _data_axes(fig)]
    assert "K_cl [N/m]" in ylabels and "B_cl [N s/m]" in ylabels and "F [N]" in ylabels
    assert not any("N/m" in y and "N s/m" in y for y in ylabels)
    # drawn from the run at every control period, not from a decimated log
    r = results["disturbance"]["backstepping"]
    disp = next(a for a in fig.get_axes() if a.get_ylabel() == "x_c - x_cd [mm]")
    assert max(len(ln.get_xdata()) for ln in disp.lines) == r.n


def test_pneumatics_has_pressures_voltages_and_flows_per_chamber(lib, results, tmp_path):
    fig = paper_report.pneumatics(lib, results["tracking"], tmp_path / "p.png", close=False)
    ylabels = {a.get_ylabel() for a in _data_axes(fig)}
    for ch in ("p1", "n1", "p2", "n2"):
        assert {f"P_{ch} [bar abs]", f"U_{ch} [V]", f"q_{ch} [g/s]"} <= ylabels
    p = next(a for a in fig.get_axes() if a.get_ylabel() == "P_p1 [bar abs]")
    r = results["tracking"]["impedance"]
    line = next(ln for ln in p.lines if ln.get_label() == controller_table.lookup("impedance").display)
    np.testing.assert_allclose(line.get_ydata(), r.state("P_p1") / 1e5)


def test_titles_name_the_scenario_and_cite_the_paper_only_for_its_own(lib, results, tmp_path):
    assert paper_report.paper_figure(scenario.load("tracking")) == "Fig. 8 (section 7.1)"
    assert paper_report.paper_figure(scenario.load("disturbance")) == "Fig. 9 (section 7.2)"
    assert paper_report.paper_figure(scenario.load("tracking", ["params.M=2.5"])) is None
    assert paper_report.paper_figure(scenario.load("disturbance", ['sensors.mode="rig"'])) is None
    assert paper_report.paper_figure(scenario.load("circle")) is None
    fig = paper_report.figure8(lib, results["tracking"], tmp_path / "t.png", close=False)
    ttl = fig.get_suptitle()
    assert "scenario 'tracking'" in ttl and "paper" not in ttl        # shortened: not the paper's settings
    user = tmp_path / "mine.toml"
    user.write_text(scenario.find("tracking").read_text())
    assert paper_report.paper_figure(scenario.load(user)) is None      # a copy elsewhere is the user's


def test_run_cli_format_and_its_refusal(tmp_path, capsys):
    assert run.main(["--generated", "--scenario", "disturbance", "--controller", "impedance", "--quiet",
                     "--format", "svg", "--out", str(tmp_path), *sum((["--set", s] for s in SHORT), [])]) == 0
    assert {p.name for p in tmp_path.glob("*.svg")} == {"fig9_disturbance.svg", "pneumatics_disturbance.svg"}
    assert run.main(["--generated", "--scenario", "disturbance", "--quiet", "--format", "jpg",
                     "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err == "error: --format jpg is not one of: png, svg, pdf\n"


# --------------------------------------------------------------------------- sweep figures
def _row(ctl, plant, levels, err, K=1500.0, B=(250.0, 500.0)):
    """A sweep row as the worker writes it (the fields the figures read), with one error on every plateau."""
    st = [{"index": i, "direction": d, "K_set_x": K, "K_set_y": K, "B_cl1": B[0], "B_cl2": B[1],
           "err_x_pct": err if "x" in d else None, "err_y_pct": err if "y" in d else None}
          for i, d in enumerate(("y", "xy", "x"))]
    return {"status": "ok", "controller": ctl, "plant": plant, "levels": levels, "stiffness": st,
            "summary": {"max_abs_err_single_axis": abs(err), "max_abs_err_xy": abs(err),
                        "mean_err_single_axis": err}, "tracking": {}}


CTLS = ("backstepping", "impedance")
GRID = [("M", [1.9, 2.1]), ("K_cl", [1500.0, 3000.0])]          # a plant grid and a schedule grid
UNITS = {"M": "kg", "K_cl": "N/m"}


@pytest.fixture
def grid_rows():
    """Two grid axes (M, K_cl) x 6 random draws of h: the error is 10 % per kg of M above 2, 20 % at the higher
    K_cl, and 0.1 % per W/(m^2 K) of h."""
    rng = np.random.default_rng(3)
    rows = []
    for c in CTLS:
        for M in (1.9, 2.1):
            for K in (1500.0, 3000.0):
                for h in rng.uniform(20, 40, 6):
                    err = 10 * (M - 2) + (20 if K == 3000.0 else 0) + 0.1 * h
                    rows.append(_row(c, {"M": M, "h": float(h)}, {"K_cl": K}, err, K=K))
    return rows


def _box_count(fig):
    import matplotlib.patches as mp
    return sum(isinstance(p, mp.PathPatch) for a in fig.get_axes() for p in a.patches)


def test_stiffness_boxes_never_pool_a_designed_grid(grid_rows, tmp_path):
    fig = plots.stiffness_errors(grid_rows, tmp_path / "s.png", "t", GRID, close=False)
    assert _box_count(fig) == 0                      # each (K_set, B) group holds runs of two M levels: points
    assert "points: one run each" in fig.get_suptitle()
    check_readable(fig)
    check_controllers_markers(fig)
    mc = [_row(c, {"h": float(h)}, {}, float(h)) for c in CTLS for h in np.linspace(20, 40, plots.BOX_MIN)]
    fig2 = plots.stiffness_errors(mc, tmp_path / "m.png", "t", [], close=False)
    assert _box_count(fig2) == 4 * len(CTLS)          # random draws only: one box per panel and controller


def check_controllers_markers(fig):
    texts = {t.get_text() for leg in _legends(fig) for t in leg.get_texts()}
    assert {controller_table.lookup(c).display for c in CTLS} <= texts


def test_sensitivity_reads_each_run_from_its_grid_point(grid_rows, tmp_path):
    fig = plots.sensitivity(grid_rows, ["M", "h"], tmp_path / "s.png", "t", GRID, close=False)
    check_readable(fig)
    ax_h = next(a for a in fig.get_axes() if a.get_xlabel().startswith("h ["))
    assert ax_h.get_xlabel() == "h [W/(m^2 K)] (plant)" and "median at its grid point" in ax_h.get_ylabel()
    pts = np.concatenate([ln.get_ydata() for ln in ax_h.lines if ln.get_linestyle() == "None"])
    # without the grid axes' 20 % (K_cl) and 2 % (M) the spread is about the h effect alone, 0.1 % x (40 - 20)
    # (each grid point's median is over its own 6 draws), not the 24 % it is pooled
    raw = [r["summary"]["max_abs_err_single_axis"] for r in grid_rows]
    assert np.ptp(raw) > 20 and np.ptp(pts) < 4
    ax_m = next(a for a in fig.get_axes() if a.get_xlabel().startswith("M ["))
    line = next(ln for ln in ax_m.lines if ln.get_linestyle() != "None")
    assert list(line.get_xdata()) == [1.9, 2.1] and np.diff(line.get_ydata())[0] == pytest.approx(2.0, abs=1.5)


def test_histograms_are_outlines_that_do_not_hide_each_other(grid_rows, tmp_path):
    fig = plots.summary_hist(grid_rows, tmp_path / "h.png", "t", grid=GRID, close=False)
    patches = [p for a in fig.get_axes() for p in a.patches]
    assert patches and not any(p.get_fill() for p in patches)
    styles = {(p.get_edgecolor(), p.get_linestyle()) for p in patches}
    assert len(styles) == len(CTLS)
    check_readable(fig)
    assert "over 4 grid points" in fig.get_suptitle()


def test_by_level_and_grid_map_carry_the_grid_axes_units(grid_rows, tmp_path):
    stats = [{"axis": a, "level": lv, "controller": c, "mean_err_single_axis": 1.0, "max_abs_err_single_axis": 2.0,
              "tracking_rms_x_mm": None} for a, lvs in GRID for lv in lvs for c in CTLS]
    fig = plots.by_level(stats, GRID, list(CTLS), tmp_path / "b.png", "t", UNITS, close=False)
    check_readable(fig)
    assert {a.get_xlabel() for a in _data_axes(fig)} == {"M [kg]", "K_cl [N/m]"}
    fig = plots.grid_map(grid_rows, GRID, tmp_path / "g.png", "t", UNITS, close=False)
    images = [a for a in fig.get_axes() if a.images]
    assert len(images) == len(CTLS)
    assert {(a.get_xlabel(), a.get_ylabel()) for a in images} == {("M [kg]", "K_cl [N/m]")}
    bar = next(a for a in fig.get_axes() if not a.images)
    assert bar.get_ylabel() == "worst |stiffness error|, single axis [%]"
    m = images[0].images[0].get_array()
    assert m.shape == (2, 2) and m[1, 0] > m[0, 0] + 15       # the higher K_cl row carries its 20 %


def test_axis_units_come_from_the_settings_they_set():
    from birthsim.batch import spec as spec_mod
    sp = spec_mod.load("gain_grid")
    assert plots.axis_units(sp) == {"scenario": "", "K_cl": "N/m", "B_cl": "N s/m"}
    rob = plots.axis_units(spec_mod.load("robustness"))
    assert rob["plant"] == "" and rob["sensing"] == ""          # cases of several units, modes: by their levels
    assert plots.axis_label("plant", rob) == "plant (level)"


def test_sweep_cli_writes_its_figures_in_the_format_asked(tmp_path, capsys):
    from birthsim import sweep as sweep_cli
    f = tmp_path / "g.toml"
    f.write_text(f"""
[sweep]
name = "g"
scenario = "disturbance"
set = {SHORT!r}
controllers = ["backstepping"]

[grid.K_cl]
set = ["schedule.K_cl"]
values = [1500.0, 2250.0]

[grid.B_cl]
set = ["schedule.B_cl1", "schedule.B_cl2"]
values = [[250.0, 500.0], [500.0, 1000.0]]
""".replace("'", '"'))
    assert sweep_cli.main([str(f), "--out", str(tmp_path / "o"), "--engine", "serial", "--quiet",
                           "--format", "pdf"]) == 0
    assert {p.name for p in (tmp_path / "o").glob("*.pdf")} == {"stiffness_errors.pdf", "summary_hist.pdf",
                                                               "by_level.pdf", "grid_map.pdf"}
    assert all(p.read_bytes()[:4] == b"%PDF" for p in (tmp_path / "o").glob("*.pdf"))
    assert sweep_cli.main([str(f), "--out", str(tmp_path / "o"), "--quiet", "--format", "eps"]) == 2
    assert capsys.readouterr().err == "error: --format eps is not one of: png, svg, pdf\n"


def test_figures_drawn_in_two_processes_are_the_files_drawn_in_one(grid_rows, tmp_path):
    """plots.write_all(parallel=True) (the sensitivity figure here, the others in a child process)
    writes the same files, byte for byte, in the same order, as the serial drawing."""
    import filecmp
    one, two = tmp_path / "one", tmp_path / "two"
    one.mkdir()
    two.mkdir()
    a = plots.write_all(grid_rows, ["M", "h"], one, "t", "png", GRID, UNITS, parallel=False)
    b = plots.write_all(grid_rows, ["M", "h"], two, "t", "png", GRID, UNITS, parallel=True)
    assert [f.name for f in a] == [f.name for f in b] and len(a) >= 3
    for f in a:
        assert filecmp.cmp(f, two / f.name, shallow=False), f.name
