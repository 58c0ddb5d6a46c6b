"""Closed-loop stiffness/damping requests checked before use: eq. (64), or each controller's own tuning.

A refusal names every violated bound (not only the first), each with the request's value and
the bound (eq. 64) or the shortfall (a controller's own margins).
"""
from __future__ import annotations

import numpy as np

from birthsim_models import controller_table
from birthsim_models import layout as L
from birthsim_models.layout import TUNING_MARGIN_NAMES as MARGIN_NAMES

from .errors import InfeasibleGainsError


def violated(margins) -> list[int]:
    """The indices of the violated margins (negative or not finite), in layout order."""
    m = np.asarray(margins, float).reshape(-1)
    return [int(i) for i in np.flatnonzero(~(m >= 0))]


def eq64_violations(margins, K_cl1, K_cl2, B_cl) -> str:
    """Every violated condition of eq. (64), each as ``LABEL = value violates eq. (64): condition; bound b``.

    ``margins`` are the four of ``tuning.gains`` (layout ``tuning_margins``): each is the
    request's quantity minus its bound, so the bound is value - margin.
    """
    m = np.asarray(margins, float).reshape(-1)
    B_cl = np.asarray(B_cl, float).reshape(2)
    values = {"K_cl1": float(K_cl1), "K_cl2": float(K_cl2), "B_cl1": float(B_cl[0]), "B_cl2": float(B_cl[1])}
    parts = []
    for i in violated(m):
        label = L.TUNING_MARGINS.names[i]               # the margin's own quantity (layout tuning_margins)
        value = values[label]
        parts.append(f"{label} = {value:.6g} violates eq. (64): {MARGIN_NAMES[i]}; bound {value - m[i]:.6g} "
                     f"{L.TUNING_MARGINS.elements[i].unit.replace('*', ' ')}")
    return "; and ".join(parts)


def margin_violations(margins, lay) -> str:
    """Every violated margin of the layout ``lay`` (a controller's own tuning), each named with its shortfall."""
    m = np.asarray(margins, float).reshape(-1)
    return "; and ".join(f"{lay.elements[i].doc} violated by {-m[i]:.4g} {lay.elements[i].unit.replace('*', ' ')}"
                         for i in violated(m))


def gains(lib, q, K_cart, B_cl, p=None, what="request"):
    """C1, C2, C5, C6, K_cl1, K_cl2 for a feasible request; InfeasibleGainsError otherwise.

    ``q`` is the joint position at which the gains are evaluated (eq. 63 depends on it
    through r2 and theta5); the error names every violated condition of eq. (64), each
    with the requested value and the bound.
    """
    K_cart = np.asarray(K_cart, float).reshape(2)
    B_cl = np.asarray(B_cl, float).reshape(2)
    for name, v in (("K_clx", K_cart[0]), ("K_cly", K_cart[1]), ("B_cl1", B_cl[0]), ("B_cl2", B_cl[1])):
        if not np.isfinite(v) or v < 0:
            raise InfeasibleGainsError(f"{what}: {name} = {v!r} must be a finite non-negative number")
    kw = {} if p is None else {"p": p}
    out = lib.gain_tuning(q=np.asarray(q, float).reshape(2), K_cart=K_cart, B_cl=B_cl, **kw)
    m = np.asarray(out.margins)
    if np.any(m < 0) or not np.all(np.isfinite(m)):
        raise InfeasibleGainsError(
            f"{what}: " + eq64_violations(m, out.K_cl1, out.K_cl2, B_cl)
            + f" (K_clx = {K_cart[0]:g}, K_cly = {K_cart[1]:g} N/m, "
            f"B_cl1 = {B_cl[0]:g}, B_cl2 = {B_cl[1]:g} N s/m at y = ({q[0]:.4f}, {q[1]:.4f}) m)")
    return out


def check(lib, q, sched, p=None, what="request", controller="backstepping"):
    """Refuse a schedule vector (layout ``sched``) that ``controller``'s tuning cannot realise at q.

    The paper's designs: eq. (64) through :func:`gains`, and K_clxy must be 0 (eq. 67 takes
    a diagonal K_cart).  A controller with its own tuning (its table entry's ``tuning``
    and ``margins``): those margins, the violated one named.  Returns the tuning's outputs.
    """
    entry = controller_table.lookup(controller)
    sched = np.asarray(sched, float).reshape(L.SCHED.size)
    if not np.all(np.isfinite(sched)):
        raise InfeasibleGainsError(f"{what}: schedule {dict(zip(L.SCHED.names, sched.tolist(), strict=True))} "
                                   f"is not finite")
    K_xy = float(sched[L.SCHED["K_clxy"]])
    if not entry.full_stiffness and K_xy != 0.0:
        raise InfeasibleGainsError(f"{what}: K_clxy = {K_xy:g} N/m, but the {controller} controller renders "
                                   f"diag(K_clx, K_cly) through eq. (67) (bound: K_clxy = 0)")
    if entry.tuning == "gain_tuning":                  # eq. (64), with the bound named by gains()
        return gains(lib, q, sched[L.SCHED["K_cart"]], sched[L.SCHED["B_cl"]], p, what)
    kw = {} if p is None else {"p": p}
    fn = getattr(lib, entry.tuning)
    if "K_clxy" in dict(fn.inputs):
        kw["K_clxy"] = K_xy
    out = fn(q=np.asarray(q, float).reshape(2), K_cart=sched[L.SCHED["K_cart"]], B_cl=sched[L.SCHED["B_cl"]], **kw)
    m = np.asarray(out.margins)
    if np.any(m < 0) or not np.all(np.isfinite(m)):
        lay = getattr(L, entry.margins.upper())
        raise InfeasibleGainsError(
            f"{what}: the {controller} controller refuses "
            + ", ".join(f"{n} = {v:g} {L.SCHED.unit(n)}" for n, v in zip(L.SCHED.names, sched, strict=True))
            + f" at y = ({q[0]:.4f}, {q[1]:.4f}) m: {margin_violations(m, lay)}")
    return out
