"""Anti-windup of the force loops' integrators: conditional integration, the same for every controller.

Not in the paper (its simulations stay inside the valves' range and the strokes).  Each law
of :mod:`controllers` integrates the force error of each cylinder, xi1 = int z3 dt
(cylinder 2, eq. 31) and xi2 = int z7 dt (cylinder 1, eq. 47; the impedance controller's PI
and the full-model controller's K_iF integrate the same errors), and the integral enters its
force loop as ``dz_F/dt = ... - K_iF xi`` (eqs. 31, 47; step 3 of :mod:`backstepping_full`;
the PI of the impedance law), K_iF >= 0 by its bounds: a positive rate of xi lowers the
cylinder's pneumatic force, a negative one raises it.  Where the plant cannot follow --
a valve that cannot deliver the flow requested, a piston on its end stop -- the force
error persists, the integral grows without bound, and after the limit it takes the time
K_iF xi / (C_F z_F) to unwind: the plateau after an end-stop contact reads off (issue 23:
6.9 % at (0.32, -0.07) m without it).

**The rule: conditional integration** (K. J. Astrom, T. Hagglund, *Advanced PID
Control*, ISA 2006, section 3.5: "conditional integration"; A. Visioli, *Practical PID
Control*, Springer 2006, section 3.4): the integrator of cylinder i is held (its rate set
to 0) only while integrating would drive further into a limit:

- **valve saturation**: valve j's request is clipped (|q_req_j - q_sat_j| > ctl_aw_q_tol
  |q_sat_j|, the inverse valve map of :class:`valve.Lookup`) and the integral moves the
  request further past the limit, ``(q_req_j - q_sat_j) dq_req_j/dxi_k dxi_k/dt > 0``
  (``dq_req/dxi`` the exact Jacobian of each law's requested flows, :func:`flow_sensitivity`,
  so the rule needs no sign convention of the A-T transform);
- **end stop**: cylinder i's measured position is within ``ctl_aw_stop_margin`` of a stroke
  end (+/- l_i/2, where the plant's end stops act, :func:`dynamics.end_stop_forces`) and the
  integral would push the piston further into that stop: at the top stop a rate that raises
  the force (dxi/dt < 0), at the bottom stop one that lowers it (dxi/dt > 0).

Why conditional integration rather than clamping or back-calculation: the valve map's
saturation is already the actuator model (a back-calculation gain would be one more
tuning with no data behind it), and clamping xi to fixed bounds would also cut the
integral that legitimately holds a static load; a held integrator keeps the value it had
when the limit was reached and resumes as soon as its error turns back towards the
interior, so a push that ends releases it at once and the next plateau starts from the
integral of the loaded equilibrium.  Integration that moves away from the limit is never
held (the loop recovers by itself).

The observer's states (layout ``xi`` group ``obs``, :mod:`observer`) are never held: the
observer is an estimator, not a controller state, and it must follow the contact force of
an end stop (an external force to the model) to be right after it.

Each cylinder has two valves, and the rule holds its integrator when *one* of them clips in
the integrator's direction (``ctl_antiwindup`` = 1, the default).  Near a pressure limit the
other valve could still move the force, but only against the stiffness loop (q_mT), and what
winds then is the conflict of the two loops: at (0.32, -0.07) m under the 50 N pushes the
paper's designs leave the model after y1's stop without the rule (backstepping at 10.8 s,
impedance at 17.3 s), and also with ``ctl_antiwindup`` = 2, which holds only while *every*
valve the integrator moves is clipped; with 1 every run finishes.  The price is authority: on a
trajectory the valves cannot feed (scenarios/figure8_fast.toml) the full-model controller's rms
x error is 99 mm with 1 against 30 mm with 2 or 0, and after a push onto the stop it leaves the
stop about 0.8 s later (docs/findings.md, "End stops and windup").

The flag per cylinder (layout ``aw``): 0 integrating; 1 held, valve saturation; 2 held,
end stop; 3 both.  ``ctl_antiwindup`` = 0 turns the rule off (the paper's integrators).
"""
from __future__ import annotations

import casadi as ca

from . import layout
from ._sym import ParamView

_XI, _M = layout.XI, layout.MEAS
# xi's force integrators by cylinder: xi1 = int z3 (cylinder 2), xi2 = int z7 (cylinder 1)
CYLINDER_OF = {"xi1": 2, "xi2": 1}
N_FORCE = _XI.groups["force"].stop - _XI.groups["force"].start
FLAG_SATURATION, FLAG_END_STOP = 1.0, 2.0


def flow_sensitivity(q_req, xi):
    """dq_req/dxi_force (4 x 2, kg/s per N s): how each requested chamber flow moves with each force
    integrator (columns xi1, xi2), the exact Jacobian of a law's q_req (an SX expression of the symbol xi)."""
    return ca.jacobian(q_req, xi[_XI["force"]])


def at_end_stop(y, l, margin):
    """(top, bottom) of one cylinder: 1 where y >= l/2 - margin, y <= -l/2 + margin (else 0)."""
    return ca.if_else(y >= l / 2 - margin, 1, 0), ca.if_else(y <= -l / 2 + margin, 1, 0)


def hold(xi_rate, dq_dxi, q_req, q_sat, meas, P: ParamView):
    """(xi_dot, aw): the integrators' rates with the held ones set to 0, and the flag per cylinder.

    ``xi_rate`` (layout xi): the law's rates; ``dq_dxi`` (4 x 2): :func:`flow_sensitivity`;
    ``q_req``, ``q_sat`` (layouts q_req, q_sat): the requested and the deliverable flows of the
    inverse valve map; ``meas``: the controller's measurements (the positions read).  The
    module docstring gives the rule.  Returns ``xi_dot`` (layout xi: the observer's rates
    unchanged) and ``aw`` (layout aw, cylinder 1 then 2).
    """
    excess = q_req - q_sat
    clipped = ca.fabs(excess) > P.ctl_aw_q_tol * ca.fabs(q_sat)
    rates = [xi_rate[i] for i in range(_XI.size)]
    flags = {}
    for col, name in enumerate(_XI.group_names("force")):
        cyl = CYLINDER_OF[name]
        r = xi_rate[_XI[name]]
        any_, all_ = 0, 1
        for j in range(layout.QREQ.size):
            winds = ca.logic_and(clipped[j], excess[j] * dq_dxi[j, col] * r > 0)
            any_ = ca.logic_or(any_, winds)
            all_ = ca.logic_and(all_, ca.logic_or(winds, dq_dxi[j, col] == 0))
        sat = ca.if_else(P.ctl_antiwindup > 1.5, ca.logic_and(any_, all_), any_)
        top, bottom = at_end_stop(meas[_M[f"y{cyl}"]], getattr(P, f"l{cyl}"), P.ctl_aw_stop_margin)
        stop = ca.logic_or(ca.logic_and(top, r < 0), ca.logic_and(bottom, r > 0))
        on = ca.if_else(P.ctl_antiwindup > 0.5, 1, 0)
        flag = on * (FLAG_SATURATION * ca.if_else(sat, 1, 0) + FLAG_END_STOP * ca.if_else(stop, 1, 0))
        rates[_XI[name]] = ca.if_else(flag > 0, 0, r)
        flags[cyl] = flag
    return ca.vertcat(*rates), ca.vertcat(*(flags[c] for c in (1, 2)))
