"""Tables as the paper lays them out, and the figures a reader compares with Figs. 8 and 9."""
from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from birthsim_models import controller_table
from birthsim_models import layout as L
from birthsim_models import params as _params

# Table 4 of the paper (simulation, section 7.2): per controller and disturbance
# direction, for K_set = 1500, 2250, 3000 N/m: displacement (mm), measured stiffness
# (N/m) and error (%).  "xy" is the diagonal disturbance.  Typed from the paper's text.
PAPER_TABLE4 = {
    "backstepping": {
        ("y", "y"): {"d_mm": [33.08, 22.29, 16.58], "K": [1511, 2243, 3001], "err": [0.77, -0.30, 0.04]},
        ("x", "x"): {"d_mm": [-33, -22, -16.6], "K": [1515, 2273, 3012], "err": [1.01, 1.01, 0.40]},
        ("xy", "y"): {"d_mm": [36.75, 23.64, 17.5], "K": [1361, 2115, 2857], "err": [-9.30, -6.00, -4.76]},
        ("xy", "x"): {"d_mm": [-32.8, -22.1, -16.4], "K": [1524, 2262, 3049], "err": [1.63, 0.55, 1.63]},
    },
    "impedance": {
        ("y", "y"): {"d_mm": [33.7, 22.29, 16.66], "K": [1483, 2243, 3001], "err": [-1.09, -0.30, 0.04]},
        ("x", "x"): {"d_mm": [-33, -22, -16.6], "K": [1515, 2273, 3012], "err": [1.01, 1.01, 0.40]},
        ("xy", "y"): {"d_mm": [37.06, 23.85, 17.5], "K": [1349, 2096, 2857], "err": [-10.06, -6.83, -4.76]},
        ("xy", "x"): {"d_mm": [-32.8, -22, -16.4], "K": [1524, 2273, 3049], "err": [1.63, 1.01, 1.63]},
    },
}
_ROWS = ((("y", "y"), "F_y only (up)"), (("x", "x"), "F_x only (left)"),
         (("xy", "y"), "both, y axis"), (("xy", "x"), "both, x axis"))


def table4(summary: dict, with_paper: bool = True) -> str:
    """Table 4 layout: ours next to the paper's, one block per controller and damping set.

    ``with_paper``: print the paper's values in brackets (only where the settings are the
    paper's: :func:`birthsim.record.is_paper`)."""
    lines = []
    table4_paper = PAPER_TABLE4 if with_paper else {}
    for ctl in controller_table.NAMES:
        st = (summary.get(ctl) or {}).get("stiffness")
        if not st:
            continue
        dampings = sorted({(e["B_cl1"], e["B_cl2"]) for e in st})
        for B in dampings:
            rows = [e for e in st if (e["B_cl1"], e["B_cl2"]) == B]
            lines.append(f"\nTable 4 ({ctl}, B_cl1 = {B[0]:g}, B_cl2 = {B[1]:g} N s/m)"
                         + ("   [paper's Table 4 in brackets]" if B == dampings[0] and ctl in table4_paper else ""))
            lines.append(f"{'disturbance':18s} {'axis':4s} {'K_set':>7s} {'disp mm':>16s} {'K_meas N/m':>18s} "
                         f"{'err %':>16s}")
            for key, label in _ROWS:
                direction, axis = key
                sel = sorted((e for e in rows if e["direction"] == direction), key=lambda e: e[f"K_set_{axis}"])
                paper = table4_paper[ctl][key] if B == dampings[0] and ctl in table4_paper else None
                for j, e in enumerate(sel):
                    K, err, d = e[f"K_meas_{axis}"], e[f"err_{axis}_pct"], e[f"d{axis}_mm"]
                    pv = (lambda k, j=j, paper=paper: f" [{paper[k][j]:>7g}]") if paper and j < 3 else (lambda k: "")
                    mark = (("" if e.get("settled", True) else "  (*)") + ("  (E)" if e.get("end_stop") else "")
                            + ("  (S)" if e.get("saturated") else ""))
                    lines.append(f"{label:18s} {axis:4s} {e[f'K_set_{axis}']:7.0f} {d:8.2f}{pv('d_mm'):>8s} "
                                 f"{K:8.0f}{pv('K'):>10s} {err:7.2f}{pv('err'):>9s}{mark}")
    if any(not e.get("settled", True) for c in controller_table.NAMES
           for e in ((summary.get(c) or {}).get("stiffness") or [])):
        lines.append("(*) not settled: the window starts less than 3 B_cl/K_cl after the force is applied, "
                     "so the error measures the settling as much as the stiffness")
    if any(e.get("end_stop") for c in controller_table.NAMES for e in ((summary.get(c) or {}).get("stiffness") or [])):
        lines.append("(E) end stop: a piston was on an end stop during the plateau (within limits.stop_margin of a "
                     "stroke end): the number measures the stop, not the controller's stiffness")
    if any(e.get("saturated") for c in controller_table.NAMES for e in ((summary.get(c) or {}).get("stiffness") or [])):
        lines.append("(S) valve saturation: a valve saturated for more than limits.sat_share_max of the window (sat_s "
                     "in summary.json): the number measures a loop clipping its valves, not the stiffness")
    if lines and table4_paper:
        lines.append("Brackets: the paper's Table 4, taken to be the periods with B_cl1 = 250, B_cl2 = 500 N s/m.")
    elif lines:
        lines.append("(the paper's values are not shown: these settings are not the paper's)")
    return "\n".join(lines)


def limits_table(summary: dict, name: str) -> str:
    """Time at each end stop, time the valves saturated and the force integrators were held, per controller of one
    scenario (``summary``: controller -> entry with ``limits``), and each run's ``stop_report``."""
    lines = [f"\nEnd stops and saturation, scenario {name!r} (s; share: of the run at a stop)",
             f"{'controller':18s} {'status':16s} {'y1 top':>7s} {'y1 bot':>7s} {'y2 top':>7s} {'y2 bot':>7s} "
             f"{'share %':>7s} {'sat P1':>7s} {'sat N1':>7s} {'sat P2':>7s} {'sat N2':>7s} {'aw1':>7s} {'aw2':>7s}"]
    reports = []
    for ctl in controller_table.NAMES:
        e = summary.get(ctl) or {}
        lim = e.get("limits")
        if not lim:
            continue
        status = e.get("status", "ok") + (", AT END STOP" if e.get("stop_report") else "")   # as the run's line
        lines.append(f"{ctl:18s} {status:16s} " + " ".join(
            f"{lim[k]:7.2f}" for k in ("t_y1_top_s", "t_y1_bottom_s", "t_y2_top_s", "t_y2_bottom_s"))
            + f" {100 * lim['stop_share']:7.1f} "
            + " ".join(f"{lim[f't_sat_{c}_s']:7.2f}" for c in ("p1", "n1", "p2", "n2"))
            + f" {lim['t_aw1_s']:7.2f} {lim['t_aw2_s']:7.2f}")
        if e.get("stop_report"):
            reports.append(f"{ctl}: {e['stop_report']}")
    return "\n".join(lines + reports)


def tracking_table(summary: dict, name: str, settle: float) -> str:
    """Tracking errors of one scenario (``summary``: controller -> entry with ``tracking``)."""
    lines = [f"\nTracking errors, scenario {name!r}, after t = {settle:g} s",
             f"{'controller':18s} {'rms x mm':>9s} {'rms y mm':>9s} {'max x mm':>9s} {'max y mm':>9s} "
             f"{'rms eK1 N/m':>12s} {'rms eK2 N/m':>12s}"]
    for ctl in controller_table.NAMES:
        tr = (summary.get(ctl) or {}).get("tracking")
        if tr:
            lines.append(f"{ctl:18s} {tr['rms_x_mm']:9.3f} {tr['rms_y_mm']:9.3f} {tr['max_x_mm']:9.3f} "
                         f"{tr['max_y_mm']:9.3f} {tr['rms_kpneu1']:12.1f} {tr['rms_kpneu2']:12.1f}")
    return "\n".join(lines)


def workspace_outline(lib, p, n=200):
    """The image of the joint-space rectangle (strokes) under the FKM, as a closed polygon."""
    l1, l2 = p[_params.INDEX["l1"]], p[_params.INDEX["l2"]]
    s = np.linspace(-1, 1, n)
    edges = [np.c_[s * l1 / 2, -np.full(n, l2 / 2)], np.c_[np.full(n, l1 / 2), s * l2 / 2],
             np.c_[-s * l1 / 2, np.full(n, l2 / 2)], np.c_[-np.full(n, l1 / 2), -s * l2 / 2]]
    q = np.vstack(edges)
    return lib.fkm.batch(q=q, p=p)


FORMATS = ("png", "svg", "pdf")     # what --format of birthsim.run and birthsim.sweep accepts
DPI = 110                            # PNG resolution: a 15 in wide figure is 1650 px, its 7 pt labels readable
TITLE_CHARS = 150                    # a scenario's description in a title, cut to one line of a 15 in figure
PA_PER_BAR = 1e5
G_PER_KG = 1e3
MM_PER_M = 1e3
# The paper's scenarios and their figures: a scenario is the paper's only as shipped (no override, exact sensors)
PAPER_FIGURES = {"tracking": "Fig. 8 (section 7.1)", "disturbance": "Fig. 9 (section 7.2)"}
REFERENCE = {"color": "k", "ls": "--", "lw": 1.0}        # references and eq. (68): black, dashed
U_CLOSED = 5.0                       # V: the MPYE's closed mid position (NOTES 2)
CHAMBERS = (("p1", "cylinder 1, cap side"), ("n1", "cylinder 1, rod side"), ("p2", "cylinder 2, cap side"),
            ("n2", "cylinder 2, rod side"))


class FigureFormatError(ValueError):
    """A ``--format`` that the figures do not support."""


def check_format(fmt: str) -> str:
    """``fmt`` if it is one of :data:`FORMATS`; else the one-line refusal naming them."""
    if fmt not in FORMATS:
        raise FigureFormatError(f"--format {fmt} is not one of: {', '.join(FORMATS)}")
    return fmt


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def style(name: str) -> dict:
    """Line properties of a controller's curves (colour and line style of the controller table), with its label."""
    c = controller_table.lookup(name)
    return {"color": c.color, "ls": c.linestyle, "lw": 1.0, "label": c.display}


def paper_figure(sc) -> str | None:
    """The paper's figure a scenario reproduces (``"Fig. 8 (section 7.1)"``), or None.

    None unless the scenario is one of :data:`PAPER_FIGURES` with the paper's settings
    (:func:`birthsim.record.is_paper`: its file of ``scenarios/`` read without any override,
    exact sensing): a user's scenario, or the paper's with other settings, is not the paper's figure.
    """
    from .record import is_paper
    return PAPER_FIGURES[sc.name] if sc.name in PAPER_FIGURES and is_paper(sc) else None


def title(sc, what: str) -> str:
    """A figure's title: what it shows and the scenario by name (and description), citing the paper's figure only
    for the paper's own scenario (:func:`paper_figure`)."""
    desc = sc.scenario.description
    cite = paper_figure(sc)
    head = f"{what}: scenario '{sc.name}'" + (f", cf. the paper's {cite}" if cite else "")
    return head + (f"\n{textwrap.shorten(desc, TITLE_CHARS)}" if desc else "")


def _legend(fig, axes, slot=None):
    """One legend for the panels ``axes``, outside every data area: in the empty panel ``slot``, else below the
    figure.  Its entries are the labelled lines of those panels, each label once."""
    seen = {}
    for a in axes:
        for h, lab in zip(*a.get_legend_handles_labels(), strict=True):
            if not lab.startswith("_"):
                seen.setdefault(lab, h)
    if slot is not None:
        slot.axis("off")
        return slot.legend(list(seen.values()), list(seen), loc="center", fontsize=8, frameon=False)
    return fig.legend(list(seen.values()), list(seen), loc="outside lower center", ncol=min(len(seen), 4),
                      fontsize=8, frameon=False)


def _label(ax, ttl: str, xlabel: str, ylabel: str) -> None:
    ax.set_title(ttl, fontsize=9)
    ax.set_xlabel(xlabel, fontsize=8)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)


def save(fig, path, close: bool = True):
    """Write ``fig`` to ``path`` in the format its suffix names (one of :data:`FORMATS`); return the figure."""
    path = Path(path)
    check_format(path.suffix.lstrip("."))
    fig.savefig(path, dpi=DPI)
    if close:
        _plt().close(fig)
    return fig


def figure8(lib, results: dict, path, close: bool = True):
    """Tracking (as the paper's Fig. 8): positions, pneumatic stiffnesses, errors, path in the x-y plane.

    One quantity per panel: x_c and y_c (mm) with their references, K_pneu1 and K_pneu2
    (N/m, the stiffness each controller tracks, its table entry's ``k_pneu``) with theirs,
    the errors (mm) after the settling window (the initial transient from the initial pose
    would set their scale), the path over the workspace.  Returns the figure.
    """
    plt = _plt()
    fig, ax = plt.subplots(2, 4, figsize=(16, 7.5), layout="constrained")
    first = next(iter(results.values()))
    sc = first.scenario
    t, ref = first.t, first.inputs.jet[: first.n, :, 0]
    Kd = L.REF.take(first.inputs.ref[: first.n], ("K_pneud1", "K_pneud2"))
    ax[0, 0].plot(t, MM_PER_M * ref[:, 0], **REFERENCE, label="reference (x_cd, y_cd, K_pneud)")
    ax[0, 1].plot(t, MM_PER_M * ref[:, 1], **REFERENCE)
    ax[0, 2].plot(t, Kd[:, 0], **REFERENCE)
    ax[0, 3].plot(t, Kd[:, 1], **REFERENCE)
    for ctl, r in results.items():
        st = style(ctl)
        K = getattr(lib, controller_table.lookup(ctl).k_pneu).batch(q=r.state("q"), P=r.state("P"),
                                                                   p=r.scenario.p_ctl())
        keep = r.t >= r.scenario.settle
        e = r.pos - r.inputs.jet[: r.n, :, 0]
        ax[0, 0].plot(r.t, MM_PER_M * r.pos[:, 0], **st)
        ax[0, 1].plot(r.t, MM_PER_M * r.pos[:, 1], **st)
        ax[0, 2].plot(r.t, K[:, 0], **st)
        ax[0, 3].plot(r.t, K[:, 1], **st)
        ax[1, 0].plot(r.t[keep], MM_PER_M * e[keep, 0], **st)
        ax[1, 1].plot(r.t[keep], MM_PER_M * e[keep, 1], **st)
        ax[1, 2].plot(MM_PER_M * r.pos[:, 0], MM_PER_M * r.pos[:, 1], **st)
    ws = workspace_outline(lib, sc.p_plant())
    ax[1, 2].plot(MM_PER_M * ws[:, 0], MM_PER_M * ws[:, 1], color="0.6", lw=1, label="workspace (strokes, Table 3)")
    ax[1, 2].plot(MM_PER_M * ref[:, 0], MM_PER_M * ref[:, 1], **REFERENCE)
    ax[1, 2].set_aspect("equal", adjustable="datalim")
    after = f"after t = {sc.settle:g} s"
    for a, (ttl, xl, yl) in zip(ax.flat, [
            ("(a) x position", "t [s]", "x_c [mm]"), ("(b) y position", "t [s]", "y_c [mm]"),
            ("(c) pneumatic stiffness, cylinder 1", "t [s]", "K_pneu1 [N/m]"),
            ("(d) pneumatic stiffness, cylinder 2", "t [s]", "K_pneu2 [N/m]"),
            (f"(e) x error {after}", "t [s]", "x_c - x_cd [mm]"), (f"(f) y error {after}", "t [s]", "y_c - y_cd [mm]"),
            ("(g) path in the x-y plane", "x_c [mm]", "y_c [mm]")], strict=False):
        _label(a, ttl, xl, yl)
    _legend(fig, ax.flat, ax[1, 3])
    fig.suptitle(title(sc, "Position and pneumatic stiffness tracking"), fontsize=11)
    return save(fig, path, close)


def figure9(lib, results: dict, path, close: bool = True):
    """Disturbance rejection (as the paper's Fig. 9): forces, schedule, displacements with eq. (68), x-y plane.

    The schedule on top, one quantity per panel (forces N with each controller's observed
    F_hat of ``models/observer.py``, stiffness N/m, damping N s/m),
    each with its own legend outside it; below, per controller, the displacements from the
    reference (mm; a 33 mm response on a 350 mm position is unreadable), each with the
    displacement eq. (68) expects, and the end effector in the x-y plane.  Returns the figure.
    """
    from .logio import observed_force
    from .metrics import expected_positions
    plt = _plt()
    fig = plt.figure(figsize=(15, 10.5), layout="constrained")
    top, bottom = fig.subfigures(2, 1, height_ratios=[1, 2.1])
    sa = top.subplots(1, 3)
    ax = bottom.subplots(2, 3)
    first = next(iter(results.values()))
    sc = first.scenario
    t = first.t
    F, S = first.inputs.fext[: first.n], first.inputs.sched[: first.n]
    sa[0].plot(t, L.FORCE.take(F, "F_ex"), color="k", lw=1, label="F_ex")
    sa[0].plot(t, L.FORCE.take(F, "F_ey"), color="0.55", lw=1, ls="-.", label="F_ey")
    for ctl, r in results.items():                  # the external-force observer's estimate (models/observer.py)
        F_hat = observed_force(lib, r)
        c = controller_table.lookup(ctl)
        for k, name in enumerate(L.F_HAT.names):
            sa[0].plot(r.t, F_hat[:, k], color=c.color, lw=0.7, ls=":" if k else "--",
                       label=f"{name}, {c.display}")
    Kx, Ky, Kxy = (L.SCHED.take(S, k) for k in ("K_clx", "K_cly", "K_clxy"))
    if np.array_equal(Kx, Ky):
        sa[1].plot(t, Kx, color="k", lw=1, label="K_clx = K_cly")
    else:
        sa[1].plot(t, Kx, color="k", lw=1, label="K_clx")
        sa[1].plot(t, Ky, color="0.55", lw=1, ls="-.", label="K_cly")
    if np.any(Kxy != 0):
        sa[1].plot(t, Kxy, color="0.3", lw=1, ls=":", label="K_clxy")
    sa[2].plot(t, L.SCHED.take(S, "B_cl1"), color="k", lw=1, label="B_cl1")
    sa[2].plot(t, L.SCHED.take(S, "B_cl2"), color="0.55", lw=1, ls="-.", label="B_cl2")
    for a, (ttl, yl) in zip(sa, [("(a) disturbance forces and the observer's F_hat", "F [N]"),
                                 ("(b) closed-loop stiffness (Cartesian)", "K_cl [N/m]"),
                                 ("(c) closed-loop damping (joints)", "B_cl [N s/m]")], strict=True):
        _label(a, ttl, "t [s]", yl)
        a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=7, frameon=False)
    y_exp, c_exp = expected_positions(lib, first)
    ref_c = first.inputs.jet[: first.n, :, 0]
    ref_q = L.REF.take(first.inputs.ref[: first.n], ("y_d1", "y_d2"))
    ax[0, 0].plot(t, MM_PER_M * (c_exp[:, 0] - ref_c[:, 0]), **REFERENCE, label="eq. (68): F / K_cl expected")
    ax[0, 1].plot(t, MM_PER_M * (c_exp[:, 1] - ref_c[:, 1]), **REFERENCE)
    ax[1, 0].plot(t, MM_PER_M * (y_exp[:, 0] - ref_q[:, 0]), **REFERENCE)
    ax[1, 1].plot(t, MM_PER_M * (y_exp[:, 1] - ref_q[:, 1]), **REFERENCE)
    for ctl, r in results.items():
        st = style(ctl)
        keep = r.t >= r.scenario.settle
        d = r.pos - r.inputs.jet[: r.n, :, 0]
        dq = r.state("q") - L.REF.take(r.inputs.ref[: r.n], ("y_d1", "y_d2"))
        ax[0, 0].plot(r.t, MM_PER_M * d[:, 0], **st)
        ax[0, 1].plot(r.t, MM_PER_M * d[:, 1], **st)
        ax[0, 2].plot(MM_PER_M * r.pos[keep, 0], MM_PER_M * r.pos[keep, 1], **st)
        ax[1, 0].plot(r.t, MM_PER_M * dq[:, 0], **st)
        ax[1, 1].plot(r.t, MM_PER_M * dq[:, 1], **st)
    ax[0, 2].set_aspect("equal", adjustable="datalim")
    for a, (ttl, xl, yl) in zip(ax.flat, [
            ("(d) x displacement and eq. (68)", "t [s]", "x_c - x_cd [mm]"),
            ("(e) y displacement and eq. (68)", "t [s]", "y_c - y_cd [mm]"),
            (f"(f) end effector in the x-y plane (after t = {sc.settle:g} s)", "x_c [mm]", "y_c [mm]"),
            ("(g) cylinder 1 displacement and eq. (68)", "t [s]", "y1 - y_d1 [mm]"),
            ("(h) cylinder 2 displacement and eq. (68)", "t [s]", "y2 - y_d2 [mm]")], strict=False):
        _label(a, ttl, xl, yl)
    _legend(fig, ax.flat, ax[1, 2])
    fig.suptitle(title(sc, "Disturbance rejection"), fontsize=11)
    return save(fig, path, close)


def pneumatics(lib, results: dict, path, close: bool = True):
    """Pressures, voltages and flows of one scenario: a column per chamber, a row per quantity, a line per controller.

    Rows: the chamber's absolute pressure (bar), its valve's set-point (V; 5 V closed), the
    chamber mass flow the controller commands (g/s, positive entering: the requested flow
    through the inverse valve map, saturated to what the valve can deliver at that
    pressure, ``q_sat`` of the log).  Returns the figure.
    """
    plt = _plt()
    fig, ax = plt.subplots(3, 4, figsize=(16, 9), layout="constrained", sharex=True)
    first = next(iter(results.values()))
    for ctl, r in results.items():
        st = style(ctl)
        for j, (ch, _) in enumerate(CHAMBERS):
            ax[0, j].plot(r.t, r.state(f"P_{ch}") / PA_PER_BAR, **st)
            ax[1, j].plot(r.t, r.cols(f"U_{ch}"), **st)
            ax[2, j].plot(r.t, G_PER_KG * r.cols(f"qsat_{ch}"), **st)
    for j, (ch, where) in enumerate(CHAMBERS):
        _label(ax[0, j], f"chamber {ch} ({where})", "", f"P_{ch} [bar abs]")
        _label(ax[1, j], f"valve {ch}", "", f"U_{ch} [V]")
        _label(ax[2, j], f"chamber {ch}: commanded flow", "t [s]", f"q_{ch} [g/s]")
        ax[1, j].axhline(U_CLOSED, color="0.6", lw=0.8, ls=":", label=f"{U_CLOSED:g} V: valve closed (mid position)")
        ax[2, j].axhline(0.0, color="0.6", lw=0.8, ls=":")
    _legend(fig, ax.flat)
    fig.suptitle(title(first.scenario, "Pressures, valve voltages and chamber flows"), fontsize=11)
    return save(fig, path, close)
