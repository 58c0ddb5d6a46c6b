"""``python -m birthsim.tune``: which dampings a stiffness request allows, where, and why not.

For a Cartesian stiffness K_cart = diag(K_clx, K_cly) (``--K 2500``, or ``--K 2000,3000``;
``--Kxy`` adds the off-diagonal of the full-model controller) at an end-effector position
(``--pos X,Y``, default the reference of scenario 7.2), each controller of the table
(``--controller NAME``, default all) is asked through its own tuning function and margins
(``models/controller_table.py``: eq. (64) for the paper's ``backstepping`` and ``impedance``,
``tuning.cartesian_feasibility`` for ``backstepping_full``).  Printed per controller:

- the joint stiffnesses K_cl1, K_cl2 of eq. (67) and every bound that no damping changes
  (K_cl1 > m1, K_cl2 > M of eq. 64), each with its margin, **every** violated one named;
- every bound on the dampings, with the smallest B_cl1 and B_cl2 it allows (each with the
  other damping at its largest, :data:`birthsim.scenario.B_CL_MAX`), found by bisection on the
  controller's margins (for eq. (64) these are 2 sqrt(m1 (K_cl1 - m1)) and 2 sqrt(M (K_cl2 - M)):
  the critically damped joints, Delta = 0 in eq. 63);
- the feasible damping region: for eq. (64) the box [B_cl1,min, B_CL_MAX] x [B_cl2,min, B_CL_MAX];
  for a region that is not a box (the full-model controller's lambda_min(B_cart) >= M) the
  smallest B_cl2 at a few B_cl1;
- with ``--B B1,B2``: that request's verdict and every bound it violates.

With ``--load F`` (a push of F newtons in every direction, LOAD_DIRECTIONS of them) or ``--load FX,FY``
(one push), each feasible controller is also asked to hold that static load
(:func:`birthsim.feasibility.check_load`): its own loaded pose (statics of its law), the chamber
pressures at the pneumatic stiffness references ``--Kpneud K1,K2`` (default scenario 7.2's 6000,
3000 N/m), against [P_atm, P_s] less ``--margin`` (below the supply) and ``--margin-atm`` (above the
atmosphere), shares of P_s - P_atm; the worst force is printed, and every infeasible one in one line
(the chamber, the pressure and the bound; or the cylinder, the position and the stroke end).

``--out FILE`` (``.png``, ``.svg`` or ``.pdf``) draws a workspace map of these limits: per
controller, the smallest B_cl1 and B_cl2 over the workspace (the joint strokes mapped through
the FKM), the points where no damping makes K_cart feasible hatched, ``--pos`` marked.
``--param NAME=VALUE`` changes the controller's parameters (``params.py`` names, e.g. M).

Exit status: 0 (the report is printed whether or not the request is feasible), 2 bad input.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from birthsim_models import controller_table
from birthsim_models import layout as L
from birthsim_models import params as _params

from . import settings
from .errors import ParameterError
from .scenario import (B_CL_MAX, F_MAX, K_CL_MAX, K_PNEUD_MAX, LOAD_MARGIN, LOAD_MARGIN_ATM, LOAD_MARGIN_BOUNDS,
                       POSITION, ConstantKpneu, ConstantReference)

BISECT_REL = 1e-9            # relative width at which the bisection of a smallest damping stops  [own]
BISECT_ITER = 80             # bisection steps: 2^-80 of B_CL_MAX is far below BISECT_REL   [own]
MAP_POINTS = 41              # grid points per joint stroke of the workspace map (41 x 41)   [own]
CURVE_POINTS = 6             # B_cl1 values at which a non-box region's boundary is printed   [own]
FORMATS = (".png", ".svg", ".pdf")


class TuneInputError(ValueError):
    """A command-line value the tuner refuses (one line, naming the value and the bound)."""


# --------------------------------------------------------------------------- the region

@dataclass
class Bound:
    """One margin of a controller's tuning at the request: its name, unit, value, and what it needs of the dampings."""
    name: str                 # the layout element (K_cl1, B_cl2, bandwidth, ...)
    doc: str                  # the condition, as the layout states it
    unit: str
    margin: float             # at the request (the given --B, else the largest dampings)
    on_damping: bool          # whether the dampings change it
    B1_min: float | None = None   # the smallest B_cl1 it allows (B_cl2 at B_CL_MAX), None if it does not bind B_cl1
    B2_min: float | None = None   # the smallest B_cl2 it allows (B_cl1 at B_CL_MAX)

    @property
    def ok(self) -> bool:
        return bool(self.margin >= 0)


@dataclass
class Region:
    """The feasible dampings of one controller at one position and stiffness."""
    controller: str
    pos: tuple
    q: np.ndarray
    K_cart: np.ndarray
    K_xy: float
    K_cl: np.ndarray                   # joint stiffnesses of eq. (67) (N/m)
    bounds: list = field(default_factory=list)
    B1_min: float | None = None        # the smallest dampings (each with the other at its largest)
    B2_min: float | None = None
    box: bool = False                  # (B1_min, B2_min) itself feasible: the region is the box above it
    curve: list = field(default_factory=list)     # (B_cl1, smallest B_cl2) along the boundary (not a box)
    request: tuple | None = None       # the --B request and whether it is feasible
    request_ok: bool | None = None

    @property
    def stiffness_ok(self) -> bool:
        return all(b.ok for b in self.bounds if not b.on_damping)


def _tuning(lib, controller: str):
    entry = controller_table.lookup(controller)
    fn = getattr(lib, entry.tuning)
    lay = getattr(L, entry.margins.upper())
    return entry, fn, lay


def margins(lib, controller: str, q, K_cart, B_cl, K_xy=0.0, p=None) -> tuple[np.ndarray, np.ndarray]:
    """(margins (n, m), K_cl (n, 2)) of ``controller``'s tuning for n dampings ``B_cl`` (n, 2) at one q and K.

    ``q`` may also be (n, 2) (the workspace map): one position per damping pair.
    """
    entry, fn, _ = _tuning(lib, controller)
    B_cl = np.atleast_2d(np.asarray(B_cl, float))
    n = B_cl.shape[0]
    q = np.asarray(q, float)
    kw = {"q": q if q.ndim == 2 else np.repeat(q[None], n, axis=0), "K_cart": np.repeat(
        np.asarray(K_cart, float).reshape(1, 2), n, axis=0), "B_cl": B_cl}
    if "K_clxy" in dict(fn.inputs):
        kw["K_clxy"] = np.full(n, float(K_xy))
    if p is not None:
        kw["p"] = p
    out = fn.batch(**kw)
    return np.asarray(out.margins, float).reshape(n, -1), np.stack([np.asarray(out.K_cl1), np.asarray(out.K_cl2)], 1)


def smallest(lib, controller, q, K_cart, K_xy=0.0, p=None, which=0, cols=None) -> np.ndarray:
    """The smallest B_cl<which+1> (N s/m) making the margins ``cols`` (default all) non-negative, the
    other damping at B_CL_MAX; by bisection on [0, B_CL_MAX] (the margins grow with the dampings).

    ``q`` (2,) or (n, 2): one answer per position.  NaN where even B_CL_MAX does not do.
    """
    q = np.atleast_2d(np.asarray(q, float))
    n = q.shape[0]

    def feasible(b):
        B = np.full((n, 2), B_CL_MAX)
        B[:, which] = b
        m, _ = margins(lib, controller, q, K_cart, B, K_xy, p)
        m = m if cols is None else m[:, cols]
        return (m >= 0).all(axis=1)

    lo, hi = np.zeros(n), np.full(n, B_CL_MAX)
    ok_hi = feasible(hi)
    ok_lo = feasible(lo)
    for _ in range(BISECT_ITER):
        if np.all((hi - lo) <= BISECT_REL * np.maximum(hi, 1.0)):
            break
        mid = 0.5 * (lo + hi)
        f = feasible(mid)
        hi, lo = np.where(f, mid, hi), np.where(f, lo, mid)
    out = np.where(ok_lo, 0.0, hi)
    return np.where(ok_hi, out, np.nan)


def region(lib, controller: str, pos, K_cart, K_xy=0.0, p=None, B_request=None) -> Region:
    """The feasible dampings of ``controller`` at ``pos`` for ``K_cart`` (see the module's doc)."""
    _, _, lay = _tuning(lib, controller)
    kw = {} if p is None else {"p": p}
    q = np.asarray(lib.ikm(pos=np.asarray(pos, float), **kw), float)
    big = np.full((1, 2), B_CL_MAX)
    m_hi, K_cl = margins(lib, controller, q, K_cart, big, K_xy, p)
    m_lo, _ = margins(lib, controller, q, K_cart, np.zeros((1, 2)), K_xy, p)
    at = m_hi[0]
    if B_request is not None:
        at = margins(lib, controller, q, K_cart, np.asarray(B_request, float).reshape(1, 2), K_xy, p)[0][0]
    reg = Region(controller, tuple(float(v) for v in pos), q, np.asarray(K_cart, float), float(K_xy), K_cl[0])
    for j, el in enumerate(lay.elements):
        on_b = not np.isclose(m_hi[0, j], m_lo[0, j], rtol=1e-12, atol=1e-12)
        reg.bounds.append(Bound(el.name, el.doc, el.unit.replace("*", " "), float(at[j]), bool(on_b)))
    if not reg.stiffness_ok:
        if B_request is not None:
            reg.request, reg.request_ok = tuple(float(b) for b in B_request), False
        return reg
    damp = [j for j, b in enumerate(reg.bounds) if b.on_damping]
    for j in damp:
        b = reg.bounds[j]
        for which in (0, 1):
            v = float(smallest(lib, controller, q, K_cart, K_xy, p, which, [j])[0])
            if v > 0:
                setattr(b, "B1_min" if which == 0 else "B2_min", v)
    reg.B1_min = float(smallest(lib, controller, q, K_cart, K_xy, p, 0)[0])
    reg.B2_min = float(smallest(lib, controller, q, K_cart, K_xy, p, 1)[0])
    corner = margins(lib, controller, q, K_cart, np.array([[reg.B1_min, reg.B2_min]]) * (1 + 1e-7), K_xy, p)[0][0]
    reg.box = bool((corner >= 0).all())
    if not reg.box:
        for b1 in reg.B1_min * np.geomspace(1.05, 20.0, CURVE_POINTS):
            b2 = _smallest_b2_at(lib, controller, q, K_cart, K_xy, p, min(b1, B_CL_MAX))
            reg.curve.append((float(min(b1, B_CL_MAX)), b2))
    if B_request is not None:
        reg.request = tuple(float(b) for b in B_request)
        reg.request_ok = bool((at >= 0).all())
    return reg


def _smallest_b2_at(lib, controller, q, K_cart, K_xy, p, b1) -> float:
    """The smallest B_cl2 feasible with B_cl1 = b1 (bisection), NaN if none."""
    lo, hi = 0.0, B_CL_MAX

    def ok(b2):
        return bool((margins(lib, controller, q, K_cart, np.array([[b1, b2]]), K_xy, p)[0] >= 0).all())

    if not ok(hi):
        return float("nan")
    if ok(lo):
        return 0.0
    for _ in range(BISECT_ITER):
        if hi - lo <= BISECT_REL * max(hi, 1.0):
            break
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


# --------------------------------------------------------------------------- text

def report(reg: Region, lib) -> str:
    """The printed region of one controller."""
    c = controller_table.lookup(reg.controller)
    Kx, Ky = reg.K_cart
    lines = [f"{reg.controller} ({c.display}; tuning {c.tuning}) at (x_c, y_c) = ({reg.pos[0]:.4f}, {reg.pos[1]:.4f}) "
             f"m, y = ({reg.q[0]:.4f}, {reg.q[1]:.4f}) m, K_clx = {Kx:g}, K_cly = {Ky:g}"
             + (f", K_clxy = {reg.K_xy:g}" if reg.K_xy else "") + " N/m",
             f"  joint stiffnesses (eq. 67): K_cl1 = {reg.K_cl[0]:.6g} N/m, K_cl2 = {reg.K_cl[1]:.6g} N/m",
             "  bounds that no damping changes:"]
    for b in (b for b in reg.bounds if not b.on_damping):
        lines.append(f"    {b.doc:72s} {'ok' if b.ok else 'VIOLATED'}, margin {b.margin:.6g} {b.unit}")
    if not reg.stiffness_ok:
        bad = [b.doc for b in reg.bounds if not b.on_damping and not b.ok]
        lines.append(f"  no damping makes this stiffness feasible here: violated {'; '.join(bad)}")
    else:
        lines.append("  bounds on the dampings (each alone, the other damping at its largest):")
        for b in (b for b in reg.bounds if b.on_damping):
            need = [f"B_cl{i + 1} >= {v:.6g} N s/m" for i, v in enumerate((b.B1_min, b.B2_min)) if v is not None]
            lines.append(f"    {b.doc:72s} needs {', '.join(need) or 'nothing'}")
        if reg.box:
            lines.append(f"  feasible dampings: B_cl1 in [{reg.B1_min:.6g}, {B_CL_MAX:g}] N s/m and B_cl2 in "
                         f"[{reg.B2_min:.6g}, {B_CL_MAX:g}] N s/m")
            lines.append(f"  smallest dampings: B_cl1 = {reg.B1_min:.6g} N s/m, B_cl2 = {reg.B2_min:.6g} N s/m"
                         + (" (critically damped joints: Delta = 0 in eq. 63)" if c.tuning == "gain_tuning" else ""))
        else:
            lines.append(f"  feasible dampings: not a box; B_cl1 > {reg.B1_min:.6g} N s/m (as B_cl2 grows), "
                         f"B_cl2 > {reg.B2_min:.6g} N s/m (as B_cl1 grows); the smallest B_cl2 along B_cl1:")
            lines.append("    " + ", ".join(f"B_cl1 = {b1:.5g} -> B_cl2 >= {b2:.5g}" for b1, b2 in reg.curve)
                         + " N s/m")
    if reg.request is not None:
        B1, B2 = reg.request
        bad = [b for b in reg.bounds if not b.ok]
        verdict = "feasible" if reg.request_ok else "INFEASIBLE: " + "; ".join(
            f"{b.doc} violated by {-b.margin:.6g} {b.unit}" for b in bad)
        lines.append(f"  request B_cl1 = {B1:g}, B_cl2 = {B2:g} N s/m: {verdict}")
    return "\n".join(lines)


def load_report(lib, reg: Region, forces, K_pneud, margin, margin_atm, p=None) -> str:
    """The static-load lines of one controller's region (module doc, ``--load``)."""
    from . import feasibility
    from .errors import InfeasibleGainsError
    B = reg.request if reg.request is not None else (B_CL_MAX, B_CL_MAX)
    sched = L.SCHED.pack({"K_clx": reg.K_cart[0], "K_cly": reg.K_cart[1], "B_cl1": B[0], "B_cl2": B[1],
                          "K_clxy": reg.K_xy})
    try:
        preds, bad = feasibility.check_load(lib, reg.q, sched, K_pneud, forces, p, reg.controller, margin, None,
                                            "load", "warn", margin_atm)
    except InfeasibleGainsError as exc:
        return f"  static load: not evaluated ({exc})"
    lo, hi = preds[0].bounds if preds else (float("nan"), float("nan"))
    done = [pr for pr in preds if pr.P is not None]
    lines = [f"  static load ({len(preds)} force(s), K_pneud = ({K_pneud[0]:g}, {K_pneud[1]:g}) N/m, pressure bounds "
             f"[{lo / 1e3:.1f}, {hi / 1e3:.1f}] kPa): " + ("feasible" if not bad else f"INFEASIBLE for {len(bad)}")]
    if done:
        top = max(done, key=lambda pr: pr.P.max())
        low = min(done, key=lambda pr: pr.P.min())
        for tag, pr, v in (("highest", top, top.P.max()), ("lowest", low, low.P.min())):
            i = int(np.argmax(pr.P) if tag == "highest" else np.argmin(pr.P))
            lines.append(f"    {tag} chamber pressure {feasibility.CHAMBERS[i]} = {v / 1e3:.1f} kPa under F = "
                         f"({pr.F[0]:.4g}, {pr.F[1]:.4g}) N, loaded pose y = ({pr.q[0]:.4f}, {pr.q[1]:.4f}) m")
    lines += [f"    F = ({pr.F[0]:.4g}, {pr.F[1]:.4g}) N"
              + ("" if pr.q is None else f", loaded pose y = ({pr.q[0]:.4f}, {pr.q[1]:.4f}) m")
              + ": " + "; ".join(pr.problems) for pr in preds if not pr.ok]
    return "\n".join(lines)


# --------------------------------------------------------------------------- the map

def workspace_map(lib, controllers, K_cart, K_xy, p, path: Path, pos=None, n: int = MAP_POINTS) -> Path:
    """Draw the smallest dampings over the workspace, per controller (two panels: B_cl1, B_cl2)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    p_vec = _params.defaults() if p is None else p
    l1, l2 = p_vec[_params.INDEX["l1"]], p_vec[_params.INDEX["l2"]]
    y1, y2 = np.meshgrid(np.linspace(-l1 / 2, l1 / 2, n), np.linspace(-l2 / 2, l2 / 2, n), indexing="ij")
    q = np.stack([y1.ravel(), y2.ravel()], 1)
    inside = (lib.workspace_margins.batch(q=q, p=p_vec) >= 0).all(axis=1)
    xy = lib.fkm.batch(q=q, p=p_vec)
    X, Y = (1e3 * xy[:, k].reshape(n, n) for k in (0, 1))
    fig, axes = plt.subplots(len(controllers), 2, figsize=(11, 4.2 * len(controllers)), squeeze=False,
                             layout="constrained")
    for r, ctl in enumerate(controllers):
        m_hi, _ = margins(lib, ctl, q, K_cart, np.full((q.shape[0], 2), B_CL_MAX), K_xy, p_vec)
        m_lo, _ = margins(lib, ctl, q, K_cart, np.zeros((q.shape[0], 2)), K_xy, p_vec)
        stiff = [j for j in range(m_hi.shape[1]) if np.allclose(m_hi[:, j], m_lo[:, j], rtol=1e-12, atol=1e-12)]
        k_ok = (m_hi[:, stiff] >= 0).all(axis=1) if stiff else np.ones(q.shape[0], bool)
        for which, ax in enumerate(axes[r]):
            B = smallest(lib, ctl, q, K_cart, K_xy, p_vec, which)
            B = np.where(inside & k_ok, B, np.nan).reshape(n, n)
            mesh = ax.pcolormesh(X, Y, B, shading="gouraud", cmap="viridis")
            bar = fig.colorbar(mesh, ax=ax, label=f"smallest B_cl{which + 1} [N s/m]")
            bar.formatter.set_useOffset(False)
            bad = (inside & ~k_ok).reshape(n, n)
            if bad.any():
                ax.contourf(X, Y, bad.astype(float), levels=[0.5, 1.5], colors="none", hatches=["///"])
                ax.plot([], [], color="k", lw=0, marker="s", mfc="none", label="no damping is feasible")
            if pos is not None:
                ax.plot(1e3 * pos[0], 1e3 * pos[1], "r+", ms=12, mew=2, label="--pos")
            ax.set_aspect("equal", adjustable="box")
            ax.set_xlabel("x_c [mm]")
            ax.set_ylabel("y_c [mm]")
            ax.set_title(f"{ctl}: smallest B_cl{which + 1} ({controller_table.lookup(ctl).tuning})", fontsize=10)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(loc="upper left", bbox_to_anchor=(0.0, -0.12), fontsize=8, ncol=2, frameon=False)
    Kx, Ky = K_cart
    fig.suptitle(f"Damping limits over the workspace for K_clx = {Kx:g}, K_cly = {Ky:g} N/m"
                 + (f", K_clxy = {K_xy:g} N/m" if K_xy else "") + " (eq. 64 and each controller's tuning)")
    fig.savefig(path)
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- command line

def _pair(text: str, flag: str, unit: str, bounds, allow_one: bool) -> np.ndarray:
    parts = [s.strip() for s in str(text).split(",")]
    if len(parts) == 1 and allow_one:
        parts = parts * 2
    if len(parts) != 2:
        raise TuneInputError(f"{flag} {text!r}: expected " + ("V or " if allow_one else "") + "V1,V2")
    out = []
    for s in parts:
        try:
            v = float(s)
        except ValueError:
            raise TuneInputError(f"{flag} {text!r}: {s!r} is not a number ({unit})") from None
        lo, hi = bounds
        if not (np.isfinite(v) and lo <= v <= hi):
            raise TuneInputError(f"{flag} {text!r}: {s} {unit} is outside [{lo:g}, {hi:g}] {unit}")
        out.append(v)
    return np.array(out)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m birthsim.tune", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--K", required=True, metavar="K|KX,KY",
                    help="Cartesian stiffness K_clx = K_cly, or K_clx,K_cly (N/m)")
    ap.add_argument("--Kxy", default="0", metavar="KXY", help="off-diagonal K_clxy (N/m; full-model controller only)")
    ap.add_argument("--pos", metavar="X,Y", help=f"end-effector position (m; default {ConstantReference().x:g},"
                                                 f"{ConstantReference().y:g}, the reference of scenario 7.2)")
    ap.add_argument("--controller", choices=(*controller_table.NAMES, "all"), default="all",
                    help="one controller of the table, or all (default)")
    ap.add_argument("--B", metavar="B1,B2", help="also judge this damping request (N s/m)")
    ap.add_argument("--load", metavar="F|FX,FY", help=f"also hold a static push: F N in every direction, or the "
                                                      f"vector FX,FY (N; at most {F_MAX:g} N)")
    ap.add_argument("--Kpneud", metavar="K1,K2", help=f"pneumatic stiffness references for --load (N/m; default "
                                                      f"{ConstantKpneu().K1:g},{ConstantKpneu().K2:g})")
    ap.add_argument("--margin", type=float, default=LOAD_MARGIN, help="share of P_s - P_atm kept below the supply "
                                                                     "(default %(default)g)")
    ap.add_argument("--margin-atm", type=float, default=LOAD_MARGIN_ATM, help="share of P_s - P_atm kept above the "
                                                                             "atmosphere (default %(default)g)")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="controller parameter override (models/params.py names), e.g. --param M=2.5")
    ap.add_argument("--out", type=Path, metavar="FILE", help="draw the workspace map (.png, .svg or .pdf)")
    ap.add_argument("--map-points", type=int, default=MAP_POINTS, metavar="N",
                    help=f"grid points per stroke of the map (default {MAP_POINTS}, at most 201)")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from .loader import StaleLibraryError, load
    try:
        K_cart = _pair(args.K, "--K", "N/m", (0.0, K_CL_MAX), True)
        K_xy = float(_pair(args.Kxy, "--Kxy", "N/m", (-K_CL_MAX, K_CL_MAX), True)[0])
        ref = ConstantReference()
        pos = _pair(args.pos, "--pos", "m", POSITION, False) if args.pos else np.array([ref.x, ref.y])
        B_req = _pair(args.B, "--B", "N s/m", (0.0, B_CL_MAX), False) if args.B else None
        forces = None
        if args.load is not None:
            from .feasibility import directions
            one = "," not in str(args.load)
            forces = (directions(_pair(args.load, "--load", "N", (0.0, F_MAX), True)[0]) if one
                      else _pair(args.load, "--load", "N", (-F_MAX, F_MAX), False)[None])
        K_pneud = (_pair(args.Kpneud, "--Kpneud", "N/m", (1e-9, K_PNEUD_MAX), False) if args.Kpneud
                   else np.array([ConstantKpneu().K1, ConstantKpneu().K2]))
        for flag, v in (("--margin", args.margin), ("--margin-atm", args.margin_atm)):
            if not (np.isfinite(v) and LOAD_MARGIN_BOUNDS[0] <= v <= LOAD_MARGIN_BOUNDS[1]):
                raise TuneInputError(f"{flag} {v!r} is outside [{LOAD_MARGIN_BOUNDS[0]:g}, {LOAD_MARGIN_BOUNDS[1]:g}]")
        if not 2 <= args.map_points <= 201:
            raise TuneInputError(f"--map-points {args.map_points} is outside [2, 201]")
        if args.out is not None and args.out.suffix.lower() not in FORMATS:
            raise TuneInputError(f"--out {args.out}: the format is named by the suffix, one of {', '.join(FORMATS)}")
        overrides = settings.parse_param_assignments(_params.PARAMS, args.param, "--param", TuneInputError)
        p = _params.pack(overrides)
        controllers = controller_table.select(args.controller)
        lib = load()
        m = lib.workspace_margins(q=lib.ikm(pos=pos, p=p), p=p)
        if not (np.asarray(m) >= 0).all():
            bad = [L.WORKSPACE_MARGIN_NAMES[i] for i in np.flatnonzero(~(np.asarray(m) >= 0))]
            raise TuneInputError(f"--pos {pos[0]:g},{pos[1]:g} m is outside the workspace: violated {'; '.join(bad)}")
        for ctl in controllers:
            if K_xy and not controller_table.lookup(ctl).full_stiffness:
                raise TuneInputError(f"--Kxy {K_xy:g} N/m: the {ctl} controller renders diag(K_clx, K_cly) "
                                     f"(bound: K_clxy = 0); choose --controller "
                                     + " or ".join(c.name for c in controller_table.CONTROLLERS if c.full_stiffness))
        if args.out is not None:
            args.out.parent.mkdir(parents=True, exist_ok=True)
    except (TuneInputError, ParameterError, settings.SettingError, StaleLibraryError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    texts = []
    for c in controllers:
        reg = region(lib, c, pos, K_cart, K_xy, p, B_req)
        text = report(reg, lib)
        if forces is not None and reg.stiffness_ok and reg.request_ok is not False:
            text += "\n" + load_report(lib, reg, forces, K_pneud, args.margin, args.margin_atm, p)
        texts.append(text)
    print("\n\n".join(texts))
    if args.out is not None:
        workspace_map(lib, controllers, K_cart, K_xy, p, args.out, pos, args.map_points)
        print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
