"""Tables as the paper lays them out, and the figures a reader compares with Figs. 8 and 9."""
from __future__ import annotations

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
                    mark = "" if e.get("settled", True) else "  (*)"
                    lines.append(f"{label:18s} {axis:4s} {e[f'K_set_{axis}']:7.0f} {d:8.2f}{pv('d_mm'):>8s} "
                                 f"{K:8.0f}{pv('K'):>10s} {err:7.2f}{pv('err'):>9s}{mark}")
    if any(not e.get("settled", True) for c in controller_table.NAMES
           for e in ((summary.get(c) or {}).get("stiffness") or [])):
        lines.append("(*) not settled: the window starts less than 3 B_cl/K_cl after the force is applied, "
                     "so the error measures the settling as much as the stiffness")
    if lines and table4_paper:
        lines.append("Brackets: the paper's Table 4, taken to be the periods with B_cl1 = 250, B_cl2 = 500 N s/m.")
    elif lines:
        lines.append("(the paper's values are not shown: these settings are not the paper's)")
    return "\n".join(lines)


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


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _style(name: str) -> tuple[str, str]:
    """(colour, tag) of a controller's curves, from the controller table (tags: the paper's subscripts)."""
    c = controller_table.lookup(name)
    return c.color, c.tag


def _finish(fig, ax, titles, xlabels, ylabels, suptitle, path):
    plt = _plt()
    for a, ttl, xl, yl in zip(ax.flat, titles, xlabels, ylabels, strict=True):
        a.set_title(ttl, fontsize=10)
        a.set_xlabel(xl)
        a.set_ylabel(yl)
        a.grid(alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=7, ncol=2, loc="best")
    fig.suptitle(suptitle)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure8(lib, results: dict, path) -> None:
    """Fig. 8: positions and references, pneumatic stiffnesses, errors, x-y path over the workspace.

    The errors are drawn after the settling window (the initial transient from the
    paper's initial pose to the reference would set their scale).
    """
    plt = _plt()
    fig, ax = plt.subplots(2, 3, figsize=(15, 8))
    first = next(iter(results.values()))
    t, ref = first.t, first.inputs.jet[: first.n, :, 0]
    ax[0, 0].plot(t, 1e3 * ref[:, 0], "k--", lw=1, label="x_cd")
    ax[0, 1].plot(t, 1e3 * ref[:, 1], "k--", lw=1, label="y_cd")
    for ctl, r in results.items():
        c, tag = _style(ctl)
        ax[0, 0].plot(r.t, 1e3 * r.pos[:, 0], color=c, lw=1, label=f"x_c {tag}")
        ax[0, 1].plot(r.t, 1e3 * r.pos[:, 1], color=c, lw=1, label=f"y_c {tag}")
        K = getattr(lib, controller_table.lookup(ctl).k_pneu).batch(q=r.state("q"), P=r.state("P"),
                                                                   p=r.scenario.p_ctl())
        ax[0, 2].plot(r.t, K[:, 0], color=c, lw=1, label=f"K_pneu1 {tag}")
        ax[0, 2].plot(r.t, K[:, 1], color=c, lw=1, ls="-.", label=f"K_pneu2 {tag}")
        keep = r.t >= r.scenario.settle
        e = r.pos - r.inputs.jet[: r.n, :, 0]
        ax[1, 0].plot(r.t[keep], 1e3 * e[keep, 0], color=c, lw=1, label=f"x_c - x_cd {tag}")
        ax[1, 1].plot(r.t[keep], 1e3 * e[keep, 1], color=c, lw=1, label=f"y_c - y_cd {tag}")
        ax[1, 2].plot(1e3 * r.pos[:, 0], 1e3 * r.pos[:, 1], color=c, lw=1, label=tag)
    Kd = L.REF.take(first.inputs.ref[: first.n], ("K_pneud1", "K_pneud2"))
    ax[0, 2].plot(t, Kd[:, 0], "k--", lw=1, label="K_pneud1")
    ax[0, 2].plot(t, Kd[:, 1], "k:", lw=1, label="K_pneud2")
    ws = workspace_outline(lib, first.scenario.p_plant())
    ax[1, 2].plot(1e3 * ws[:, 0], 1e3 * ws[:, 1], color="0.6", lw=1, label="workspace (strokes)")
    ax[1, 2].plot(1e3 * ref[:, 0], 1e3 * ref[:, 1], "k--", lw=1, label="reference")
    ax[1, 2].set_aspect("equal", adjustable="datalim")
    titles = ["(a) x position", "(b) y position", "(c) pneumatic stiffnesses",
              f"(d) x error after t = {first.scenario.settle:g} s",
              f"(e) y error after t = {first.scenario.settle:g} s",
              "(f) path in the x-y plane"]
    xl = ["t [s]"] * 5 + ["x_c [mm]"]
    yl = ["x_c [mm]", "y_c [mm]", "K_pneu [N/m]", "e_x [mm]", "e_y [mm]", "y_c [mm]"]
    _finish(fig, ax, titles, xl, yl, f"Position and pneumatic stiffness tracking ({first.scenario.name}; "
            f"cf. the paper's Fig. 8)", path)


def figure9(lib, results: dict, path) -> None:
    """Fig. 9: forces, stiffness/damping schedule, x-y plane, displacements with eq. (68).

    Displacements from the reference are drawn instead of positions (a 33 mm response
    on a 350 mm position is unreadable), each with the displacement eq. (68) expects.
    """
    from .metrics import expected_positions
    plt = _plt()
    fig, ax = plt.subplots(2, 3, figsize=(15, 8))
    first = next(iter(results.values()))
    t = first.t
    F, S = first.inputs.fext[: first.n], first.inputs.sched[: first.n]
    ax[0, 0].plot(t, L.FORCE.take(F, "F_ex"), "k", lw=1, label="F_ex")
    ax[0, 0].plot(t, L.FORCE.take(F, "F_ey"), "k--", lw=1, label="F_ey")
    ax[0, 1].plot(t, L.SCHED.take(S, "K_clx"), "tab:green", lw=1, label="K_clx = K_cly [N/m]")
    ax[0, 1].plot(t, L.SCHED.take(S, "B_cl1"), "tab:purple", lw=1, label="B_cl1 [N s/m]")
    ax[0, 1].plot(t, L.SCHED.take(S, "B_cl2"), "tab:orange", lw=1, label="B_cl2 [N s/m]")
    y_exp, c_exp = expected_positions(lib, first)
    ref_c = first.inputs.jet[: first.n, :, 0]
    ref_q = L.REF.take(first.inputs.ref[: first.n], ("y_d1", "y_d2"))
    ax[1, 0].plot(t, 1e3 * (c_exp[:, 0] - ref_c[:, 0]), "k--", lw=1, label="F_ex / K_clx (68)")
    ax[1, 1].plot(t, 1e3 * (c_exp[:, 1] - ref_c[:, 1]), "k--", lw=1, label="F_ey / K_cly (68)")
    ax[1, 2].plot(t, 1e3 * (y_exp[:, 0] - ref_q[:, 0]), "k--", lw=1, label="F_e1 / K_cl1 (68)")
    ax[1, 2].plot(t, 1e3 * (y_exp[:, 1] - ref_q[:, 1]), "k:", lw=1, label="F_e2 / K_cl2 (68)")
    for ctl, r in results.items():
        c, tag = _style(ctl)
        keep = r.t >= r.scenario.settle
        d = r.pos - r.inputs.jet[: r.n, :, 0]
        ax[0, 2].plot(1e3 * r.pos[keep, 0], 1e3 * r.pos[keep, 1], color=c, lw=1, label=tag)
        ax[1, 0].plot(r.t, 1e3 * d[:, 0], color=c, lw=1, label=f"x_c - x_cd {tag}")
        ax[1, 1].plot(r.t, 1e3 * d[:, 1], color=c, lw=1, label=f"y_c - y_cd {tag}")
        dq = r.state("q") - L.REF.take(r.inputs.ref[: r.n], ("y_d1", "y_d2"))
        ax[1, 2].plot(r.t, 1e3 * dq[:, 0], color=c, lw=1, label=f"y1 - y_d1 {tag}")
        ax[1, 2].plot(r.t, 1e3 * dq[:, 1], color=c, lw=1, ls="-.", label=f"y2 - y_d2 {tag}")
    ax[0, 2].set_aspect("equal", adjustable="datalim")
    titles = ["(a) disturbance forces", "(b) closed-loop stiffness and damping",
              f"(c) end effector in the x-y plane (after t = {first.scenario.settle:g} s)",
              "(d) x displacement and eq. (68)", "(e) y displacement and eq. (68)",
              "(f) joint displacements and eq. (68)"]
    xl = ["t [s]", "t [s]", "x_c [mm]", "t [s]", "t [s]", "t [s]"]
    yl = ["F [N]", "K_cl [N/m], B_cl [N s/m]", "y_c [mm]", "dx_c [mm]", "dy_c [mm]", "dy_i [mm]"]
    _finish(fig, ax, titles, xl, yl, f"Disturbance rejection ({first.scenario.name}; cf. the paper's Fig. 9)", path)
