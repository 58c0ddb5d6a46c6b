"""Closed-loop stiffness/damping requests checked against eq. (64) before use."""
from __future__ import annotations

import numpy as np

from birthsim_models.layout import TUNING_MARGIN_NAMES as MARGIN_NAMES

from .errors import InfeasibleGainsError


def gains(lib, q, K_cart, B_cl, p=None, what="request"):
    """C1, C2, C5, C6, K_cl1, K_cl2 for a feasible request; InfeasibleGainsError otherwise.

    ``q`` is the joint position at which the gains are evaluated (eq. 63 depends on it
    through r2 and theta5); the error names the violated condition of eq. (64), the
    requested value and the bound.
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
        i = int(np.flatnonzero(~(m >= 0))[0])
        value = {0: out.K_cl1, 1: out.K_cl2, 2: B_cl[0], 3: B_cl[1]}[i]
        bound = float(value - m[i])
        label = {0: "K_cl1", 1: "K_cl2", 2: "B_cl1", 3: "B_cl2"}[i]
        raise InfeasibleGainsError(
            f"{what}: {label} = {float(value):.6g} violates eq. (64): {MARGIN_NAMES[i]}; "
            f"bound {bound:.6g} (K_clx = {K_cart[0]:g}, K_cly = {K_cart[1]:g} N/m, "
            f"B_cl1 = {B_cl[0]:g}, B_cl2 = {B_cl[1]:g} N s/m at y = ({q[0]:.4f}, {q[1]:.4f}) m)")
    return out
