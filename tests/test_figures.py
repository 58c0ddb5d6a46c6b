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
    """Every data panel: x and y labels with one unit each; no legend over any data panel."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for a in _data_axes(fig):
        xlabel = a.get_xlabel() or next((b.get_xlabel() for b in a.get_shared_x_axes().get_siblings(a)
                                         if b.get_xlabel()), "")        # a shared time axis is labelled once
        for lab in (xlabel, a.get_ylabel()):
            assert len(UNIT.findall(lab)) == 1, (a.get_title(), lab)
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
