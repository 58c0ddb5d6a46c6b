"""The tracking scenario of section 7.1 along its reference, for the size of a difference.

x_cd(t) = 0.3 + 0.004 t, y_cd(t) = -0.03 + 0.025 sin(500 x_cd(t)) (as printed in section
7.1), over 0-30 s (the paper gives no duration; x_cd then ends at 0.42 m, inside the
workspace).  The joint references and their three derivatives follow from the IKM (4) by
exact differentiation in t.  Every state is on its reference (all errors zero): y = y_d,
v = v_d, F_pneu = F*_pneu, K_pneu = K_pneud; the real controls are the derived laws
there.  The pneumatic stiffness references of the paper are random steps; here they are held
at constant mid-range values (K_pneud1 = 4000 N/m, K_pneud2 = 2000 N/m) — they only
enter the terms K_pneu v and the stiffness laws.  Gains: C1, C2, C5, C6 from (63), (67) at
the reference with K_clx = K_cly = 2000 N/m, B_cl1 = 300, B_cl2 = 400 N s/m; C3, C4, C7, C8,
K_i3, K_i7 as in section 7.

The result is a :data:`~.engine.Sample` over the time grid: any base-symbol expression can
be evaluated along it.
"""
from __future__ import annotations

import functools

import numpy as np
import sympy as sp

from . import derivations as D
from . import notation as n
from .engine import Sample, evaluate
from .paper_forms import FORMS as STATED
from .space import tuning

DURATION = 30.0
N_TIMES = 3001
K_PNEUD = (4000.0, 2000.0)
LABEL = "tracking 7.1 (0-30 s, on the reference)"


def _joint_reference_exprs():
    """y_di(t) and three time derivatives from x_cd(t), y_cd(t) through the IKM (4)."""
    ref = STATED.tracking_reference()
    ikm = STATED.eq4()
    sub = {n.x_c: ref["x_cd"], n.y_c: ref["y_cd"]}
    y1 = ikm["r4"].xreplace(sub) - n.k1
    y2 = ikm["r2"].xreplace(sub) - n.k2
    out = {}
    for names, e in (((n.y_d1, n.v_d1, n.a_d1, n.j_d1), y1), ((n.y_d2, n.v_d2, n.a_d2, n.j_d2), y2)):
        for sym in names:
            out[sym] = e
            e = sp.diff(e, n.t)
    return out


@functools.lru_cache(maxsize=1)
def tracking() -> Sample:
    """The scenario sample (see the module docstring)."""
    pv = n.PARAM_VALUES
    t = np.linspace(0.0, DURATION, N_TIMES)
    s: Sample = {n.t: t}
    for sym, e in _joint_reference_exprs().items():
        s[sym] = evaluate(e, s, pv)
    s.update({n.y1: s[n.y_d1], n.y2: s[n.y_d2], n.v1: s[n.v_d1], n.v2: s[n.v_d2],
              n.dv1: s[n.a_d1], n.dv2: s[n.a_d2], n.sgn1: np.sign(s[n.v_d1]), n.sgn2: np.sign(s[n.v_d2]),
              n.z3i: np.zeros_like(t), n.z7i: np.zeros_like(t)})
    for i, Kd in zip((1, 2), K_PNEUD, strict=True):
        c = n.CYL[i]
        s[c["K_d"]], s[c["dK_d"]], s[c["K"]] = np.full_like(t, Kd), np.zeros_like(t), np.full_like(t, Kd)
        s[n.dK_pneu1 if i == 1 else n.dK_pneu2] = np.zeros_like(t)       # K_pneu follows K_pneud exactly
    st = STATED.tracking_settings()
    s.update({n.K_clx: np.full_like(t, st["K_clx"]), n.K_cly: np.full_like(t, st["K_cly"]),
              n.B_cl1: np.full_like(t, st["B_cl1"]), n.B_cl2: np.full_like(t, st["B_cl2"])})
    s.update(tuning(s, s[n.y_d1], s[n.y_d2]))
    s.update({sym: np.full_like(t, v) for sym, v in STATED.section7_gains().items()})
    bs = D.backstepping()
    s[n.F_pneu2] = evaluate(bs.F2s, s, pv)
    s[n.F_pneu1] = evaluate(bs.F1s, s, pv)
    s[n.dF_pneu1_star] = evaluate(bs.dF1s, s, pv)
    s[n.q_mA2] = evaluate(bs.qA2, s, pv)
    s[n.q_mT2] = evaluate(bs.qT2, s, pv)
    s[n.q_mA1] = evaluate(bs.qA1_explicit, s, pv)
    s[n.q_mT1] = evaluate(bs.qT1, s, pv)
    rates = D.model_rates()
    s[n.dF_pneu2] = evaluate(rates[n.F_pneu2], s, pv)
    s[n.dF_pneu1] = evaluate(rates[n.F_pneu1], s, pv)
    return s
