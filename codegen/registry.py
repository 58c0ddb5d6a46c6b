"""Every generated function, declared once: name, equations, inputs and outputs.

Each entry builds a CasADi ``Function`` whose last input is the parameter vector ``p``
(see :mod:`birthsim_models.params`).  The same list serves the C generator and the
CasADi evaluation path of the runtime (``birthsim.load(generated=False)``), so the two
can never disagree about what a function is.

The functions that read the servovalve map (``valve_flow``, ``valve_voltage``,
``plant_rhs``, ``plant_step`` and every controller) take the packed map as their input
``valve_map`` (before ``p``; layout :mod:`birthsim_models.valve_data`): the map is data
read at run time, not constants compiled in.  They are MX compositions of SX functions
that never see the map and of the two lookups of a :class:`valve.Lookup` (the C kernels
of ``codegen/c/birthsim_vmap.c`` for the generator, CasADi interpolants for the CasADi
path), which receive the map by pointer.

Vector conventions: q = (y1, y2); pos = (x_c, y_c); P = (P_p1, P_n1, P_p2, P_n2);
x, U, meas, ref, sched, xi, X, u and the controller outputs: the layouts of
:mod:`birthsim_models.layout` (sizes from there, element names in the manifest).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import casadi as ca

from birthsim_models import backstepping as bs
from birthsim_models import backstepping_full as bsf
from birthsim_models import control_model as cm
from birthsim_models import control_model_full as cmf
from birthsim_models import controller_table
from birthsim_models import controllers as ctl
from birthsim_models import dynamics, estimation, kinematics as kin, layout, params, plant, reference_jet, tuning
from birthsim_models import antiwindup, observer
from birthsim_models import load as load_model
from birthsim_models import valve as valve_model
from birthsim_models import valve_data
from birthsim_models._sym import ParamView, p_sym


@dataclass(frozen=True)
class Spec:
    name: str
    equations: str
    doc: str
    build: Callable[["Context"], ca.Function]


class Context:
    """What the builders share: the symbolic parameter vector and the valve-map lookup."""

    def __init__(self, lookup: valve_model.Lookup):
        self.lookup = lookup
        self.p = p_sym()
        self.P = ParamView(self.p)

    def mx_inputs(self, **sizes):
        """MX symbols by name, ``valve_map`` (unless the lookup has its map built in) and ``p`` last:
        the inputs of a composition."""
        if self.lookup is None or self.lookup.takes_map:
            sizes.setdefault("valve_map", valve_data.N)
        sizes.setdefault("p", p_sym().numel())
        return {name: ca.MX.sym(name, n) for name, n in sizes.items()}

    @staticmethod
    def map_of(s: dict) -> list:
        """The ``valve_map`` argument of a composition's inputs ``s``, as a list (empty: built in)."""
        return [s["valve_map"]] if "valve_map" in s else []

    def fn(self, name, inputs: dict, outputs: dict) -> ca.Function:
        ins = list(inputs.values()) + [self.p]
        names = list(inputs.keys()) + ["p"]
        return ca.Function(name, ins, [ca.densify(ca.SX(o)) for o in outputs.values()], names, list(outputs.keys()),
                           {"cse": True})


def _sym(name, n, m=1):
    return ca.SX.sym(name, n, m)


def _unary(name, arg, size, out, f):
    """The builder of ``name``: one input ``arg`` of ``size`` entries, one output ``out = f(arg, P)``."""
    def build(c):
        x = _sym(arg, size)
        return c.fn(name, {arg: x}, {out: f(x, c.P)})
    return build


_fkm = _unary("fkm", "q", 2, "pos", kin.fkm)
_ikm = _unary("ikm", "pos", 2, "q", kin.ikm)
_jacobian = _unary("jacobian", "q", 2, "J", kin.jacobian)
_workspace = _unary("workspace_margins", "q", 2, "margins", kin.workspace_margins)
_mass = _unary("mass_matrix", "q", 2, "M", dynamics.mass_matrix)
_gravity = _unary("gravity", "q", 2, "G", dynamics.gravity)
_friction = _unary("friction", "qdot", 2, "D", dynamics.friction)


def _lugre_friction(c):
    qd, zb = _sym("qdot", 2), _sym("zb", 2)
    return c.fn("lugre_friction", {"qdot": qd, "zb": zb},
                {"F_f": dynamics.lugre_friction(qd, zb, c.P), "zb_dot": dynamics.lugre_bristle_rate(qd, zb, c.P)})


def _lugre_bristle_update(c, law=None):
    qd, zb, tau = _sym("qdot", 2), _sym("zb", 2), _sym("h", 1)
    return c.fn("lugre_bristle_update" + _law_suffix(law), {"qdot": qd, "zb": zb, "h": tau},
                {"zb_next": dynamics.lugre_bristle_update(qd, zb, tau, c.P, law)})


def _law_suffix(law) -> str:
    """The name suffix of a function generated for one plant friction law ("" for either, by the parameter)."""
    dynamics.check_law(law)
    return "" if law is None else "_" + law


def _passive(c):
    q = _sym("q", 2)
    return c.fn("passive_joints", {"q": q}, {"theta": ca.vertcat(*kin.passive_joints(q, c.P))})


def _coriolis(c):
    q, qd = _sym("q", 2), _sym("qdot", 2)
    return c.fn("coriolis", {"q": q, "qdot": qd}, {"C": dynamics.coriolis(q, qd, c.P)})


def _est_accel(c):
    q, qd, Pc, vs = _sym("q", 2), _sym("qdot", 2), _sym("P", 4), _sym("v_sgn", 1)
    a, Av, Aq = estimation.known_acceleration(q, qd, Pc, vs, c.P)
    return c.fn("est_accel", {"q": q, "qdot": qd, "P": Pc, "v_sgn": vs}, {"a": a, "A_v": Av, "A_q": Aq})


def _f_pneu(c):
    Pc = _sym("P", 4)
    F, Fext = dynamics.pneumatic_forces(Pc, c.P)
    return c.fn("f_pneu", {"P": Pc}, {"F_pneu": F, "F_pext": Fext})


def _k_pneu(c):
    q, Pc = _sym("q", 2), _sym("P", 4)
    K1 = cm.k_pneu(q[0], Pc[0], Pc[1], c.P.S_p1, c.P.S_n1, c.P.l1, c.P.ctl_k)
    K2 = cm.k_pneu(q[1], Pc[2], Pc[3], c.P.S_p2, c.P.S_n2, c.P.l2, c.P.ctl_k)
    return c.fn("k_pneu", {"q": q, "P": Pc}, {"K": ca.vertcat(K1, K2)})


def _k_pneu_full(c):
    q, Pc = _sym("q", 2), _sym("P", 4)
    K = [cmf.k_pneu(q[i - 1], Pc[2 * i - 2], Pc[2 * i - 1], *cmf.cylinder_params(c.P, i), c.P.ctl_k) for i in (1, 2)]
    return c.fn("k_pneu_full", {"q": q, "P": Pc}, {"K": ca.vertcat(*K)})


def _at(c):
    q, qm = _sym("q", 2), _sym("q_m", 4)
    A1, T1 = cm.at_transform(q[0], qm[0], qm[1], c.P.l1)
    A2, T2 = cm.at_transform(q[1], qm[2], qm[3], c.P.l2)
    return c.fn("at_transform", {"q": q, "q_m": qm}, {"q_AT": ca.vertcat(A2, T2, A1, T1)})


def _at_inv(c):
    q, u = _sym("q", 2), _sym("q_AT", 4)
    p1, n1 = cm.at_inverse(q[0], u[2], u[3], c.P.l1)
    p2, n2 = cm.at_inverse(q[1], u[0], u[1], c.P.l2)
    return c.fn("at_inverse", {"q": q, "q_AT": u}, {"q_m": ca.vertcat(p1, n1, p2, n2)})


def _valve_flow(c):
    s = c.mx_inputs(U=4, P=4)
    q = plant.valve_flows(c.lookup, s["U"], s["P"], c.map_of(s), ParamView(s["p"]))
    return ca.Function("valve_flow", list(s.values()), [q], list(s), ["q_m"])


def _valve_voltage(c):
    s = c.mx_inputs(q_m=4, P=4)
    U, q_sat = c.lookup.inverse(s["q_m"], s["P"], *c.map_of(s))
    return ca.Function("valve_voltage", list(s.values()), [U, q_sat], list(s), ["U", "q_sat"])


def _plant_rhs(c):
    """The plant's derivative with the flows of the map: plant_rhs_flows after valve_flow."""
    rhs, flows = _plant_rhs_flows(c), _valve_flow(c)
    s = c.mx_inputs(x=layout.STATE.size, U=layout.VOLTAGES.size, F_cart=layout.FORCE.size)
    x, p = s["x"], s["p"]
    xdot = rhs(x, flows(s["U"], x[layout.STATE["P"]], *c.map_of(s), p), s["F_cart"], p)
    return ca.Function("plant_rhs", list(s.values()), [xdot], list(s), ["xdot"])


def _plant_rhs_flows(c, bristles=True, law=None, gamma3_given=False):
    """plant_rhs_flows; with ``gamma3_given`` (the plant step's right-hand side) an input
    ``gamma3_sin_cos`` = (sin gamma3, cos gamma3) before ``p`` (:class:`kin.Gamma3Given`)."""
    x, qm, F = _sym("x", layout.STATE.size), _sym("q_m", layout.FLOWS.size), _sym("F_cart", layout.FORCE.size)
    name = ("plant_rhs_flows" if bristles else "plant_rhs_flows_held") + _law_suffix(law)
    inputs, P = {"x": x, "q_m": qm, "F_cart": F}, c.P
    if gamma3_given:
        inputs["gamma3_sin_cos"] = _sym("gamma3_sin_cos", 2)
        P = kin.Gamma3Given(c.p, (inputs["gamma3_sin_cos"][0], inputs["gamma3_sin_cos"][1]))
    return c.fn(name, inputs, {"xdot": plant.rhs_flows(x, qm, F, P, bristles, law)})


def _flat(f: ca.Function) -> ca.Function:
    """``f`` (an MX graph of SX functions, no lookups) expanded into one SX function, the same
    name, inputs and outputs: the C is one straight-line body in which the compiler schedules
    every stage together and the parameters' common subexpressions are computed once.  Each
    instruction is the one the calls held, in the same order on the same operands: the results
    are bit for bit those of the graph (tests/test_fast_paths.py)."""
    e = f.expand()
    return ca.Function(f.name(), e.sx_in(), e.call(e.sx_in()), f.name_in(), f.name_out(), {"cse": True})


def _split_step_mx(c, name, input_names, law=None):
    """One plant step (plant.split_step) as an MX graph calling SX functions.

    RK4 calls the right-hand side with the bristles held (plant_rhs_flows_held) four
    times, the bristle update is called before and after; the C then holds each of them
    once instead of inlined copies (for a law-specific step the simulator runs, :func:`_flat`
    inlines them: 18 % less time per step, measured on the generated C); sin gamma3 and
    cos gamma3 (the kinematics' constants, :func:`kin.theta1_sin_cos`) are evaluated once
    per step and passed to the four.
    ``law``: the plant friction law it evaluates (None: both, the parameter friction_lugre
    picks; :func:`dynamics.plant_friction`).
    """
    rhs_fn = _plant_rhs_flows(c, bristles=False, law=law, gamma3_given=True)
    bristle_fn = _lugre_bristle_update(c, law)
    x = ca.MX.sym("x", layout.STATE.size)
    w = ca.MX.sym(input_names[0], 4)
    F = ca.MX.sym("F_cart", 2)
    h = ca.MX.sym("h")
    p = ca.MX.sym("p", rhs_fn.size1_in(4))
    gamma3 = p[params.INDEX["gamma3"]]
    sin_cos = ca.vertcat(ca.sin(gamma3), ca.cos(gamma3))
    f = lambda xx: rhs_fn(xx, w, F, sin_cos, p)
    bristles = lambda xx, tau: bristle_fn(xx[layout.STATE["qdot"]], xx[layout.STATE["zb"]], tau, p)
    return ca.Function(name, [x, w, F, h, p], [plant.split_step(f, bristles, x, h)],
                       ["x", input_names[0], "F_cart", "h", "p"], ["x_next"])


def _plant_step(c, law=None):
    """One plant step with the valve flows read from the map once, at the start of the step.

    The map lookups cost twice the rest of the right-hand side; holding the four chamber
    flows over one 0.1 ms sub-step (while the pressures, the temperatures and the
    mechanics are integrated by RK4) changes the flows by far less than the map's own
    resolution (dP over a step is a few hundred Pa) and halves the simulation time.
    ``law`` None: ``plant_step``, both friction laws, the parameter picks; "eq9", "lugre":
    ``plant_step_eq9``, ``plant_step_lugre``, that law only (the same numbers for that
    parameter value, without the other law's cost): the C driver calls the one of the
    run's parameter (birthsim_plant_step_fn of birthsim_sim.c).
    """
    name = "plant_step" + _law_suffix(law)
    flows = _valve_flow(c)
    step = _split_step_mx(c, name + "_flows", ["q_m"], law)
    if law is not None:
        step = _flat(step)
    s = c.mx_inputs(x=layout.STATE.size, U=4, F_cart=2, h=1)
    x, p = s["x"], s["p"]
    q = flows(s["U"], x[layout.STATE["P"]], *c.map_of(s), p)
    return ca.Function(name, list(s.values()), [step(x, q, s["F_cart"], s["h"], p)], list(s), ["x_next"])


def _plant_step_flows(c):
    return _split_step_mx(c, "plant_step_flows", ["q_m"])


def _plant_mechanics_jacobian(c):
    x, F = _sym("x", layout.STATE.size), _sym("F_cart", layout.FORCE.size)
    return c.fn("plant_mechanics_jacobian", {"x": x, "F_cart": F}, {"J": plant.mechanics_jacobian(x, F, c.P)})


def _plant_imex_matrices(c, law=None):
    x, h = _sym("x", layout.STATE.size), _sym("h", 1)
    J, W_inv = plant.imex_matrices(x, h, c.P, law=law)
    return c.fn("plant_imex_matrices" + _law_suffix(law), {"x": x, "h": h}, {"J": J, "W_inv": W_inv})


def _plant_step_imex(c, law=None):
    """One linearly implicit plant step (plant.imex_step) as an MX graph calling SX functions.

    As in plant_step, the four valve flows are read from the map once, at the start of the
    step, and held over it (here a whole 1 ms control period): reading them at each of the
    four stages doubles the step's cost (the lookups are the most expensive part) and moves
    the paper's metrics by less than 1e-3 mm (docs/integrators.md); for the chambers' explicit
    stability either way is forward Euler's |h lambda| < 2 on the real axis.  ``law`` None:
    ``plant_step_imex``, both friction laws (the parameter picks), the held right-hand side,
    the 4x4 matrices and the bristle update each one SX function of the C; "eq9":
    ``plant_step_imex_eq9``, eq. (9) only, sin/cos gamma3 once per step and the part after
    the lookups inlined (:func:`_flat`), the same numbers: the C driver's step of such a run.
    """
    name = "plant_step_imex" + _law_suffix(law)
    flows, bristle_fn = _valve_flow(c), _lugre_bristle_update(c, law)
    rhs_fn = _plant_rhs_flows(c, bristles=False, law=law, gamma3_given=law is not None)
    mat_fn = _plant_imex_matrices(c, law)
    x, q0 = ca.MX.sym("x", layout.STATE.size), ca.MX.sym("q_m", layout.FLOWS.size)
    F, h, p = ca.MX.sym("F_cart", layout.FORCE.size), ca.MX.sym("h"), ca.MX.sym("p", params.N_PARAMS)
    if law is None:
        f = lambda xx: rhs_fn(xx, q0, F, p)
    else:
        gamma3 = p[params.INDEX["gamma3"]]
        sin_cos = ca.vertcat(ca.sin(gamma3), ca.cos(gamma3))
        f = lambda xx: rhs_fn(xx, q0, F, sin_cos, p)
    bristles = lambda xx, tau: bristle_fn(xx[layout.STATE["qdot"]], xx[layout.STATE["zb"]], tau, p)
    matrices = lambda xx: mat_fn(xx, h, p)
    step = ca.Function(name + "_flows", [x, q0, F, h, p], [plant.imex_step(f, matrices, bristles, x, h)],
                       ["x", "q_m", "F_cart", "h", "p"], ["x_next"])
    if law is not None:
        step = _flat(step)
    s = c.mx_inputs(x=layout.STATE.size, U=layout.VOLTAGES.size, F_cart=layout.FORCE.size, h=1)
    q = flows(s["U"], s["x"][layout.STATE["P"]], *c.map_of(s), s["p"])
    return ca.Function(name, list(s.values()), [step(s["x"], q, s["F_cart"], s["h"], s["p"])], list(s), ["x_next"])


_plant_energy = _unary("plant_energy", "x", layout.STATE.size, "E", plant.energy)


def _cm_rhs(c):
    X, u, sgn = _sym("X", layout.CM_STATE.size), _sym("u", layout.CM_INPUT.size), _sym("sgn", 2)
    return c.fn("control_model_rhs", {"X": X, "u": u, "sgn": sgn}, {"Xdot": cm.rhs(X, u, c.P, sgn)})


_XI_FORCE = layout.XI.groups["force"].stop - layout.XI.groups["force"].start   # the paper's z3i, z7i


def _virtual(c):
    X, ref, xi = _sym("X", layout.CM_STATE.size), _sym("ref", layout.REF.size), _sym("xi", _XI_FORCE)
    C, sgn = _sym("C", 4), _sym("sgn", 2)
    U = _sym("U", layout.CM_INPUT.size)
    d = bs.derive(X, U, ref, C, xi, sgn, c.P)
    return c.fn("virtual_controls", {"X": X, "ref": ref, "C": C, "sgn": sgn},
                {"F2s": d["F2s"], "dF2s": d["dF2s"], "F1s": d["F1s"], "dF1s": d["dF1s"]})


def _laws(c):
    X, ref, xi = _sym("X", layout.CM_STATE.size), _sym("ref", layout.REF.size), _sym("xi", _XI_FORCE)
    C, sgn = _sym("C", 4), _sym("sgn", 2)
    U = _sym("U", layout.CM_INPUT.size)
    d = bs.derive(X, U, ref, C, xi, sgn, c.P)
    return c.fn("backstepping_laws", {"X": X, "ref": ref, "C": C, "xi": xi, "sgn": sgn},
                {"z": d["z"], "u": d["u"], "V": bs.lyapunov(d["z"], xi, c.P)})


def _load_pressures(c, dead: bool):
    """The chamber pressures that hold a static end-effector force at the loaded pose (models/load.py)."""
    q, F, K = _sym("q", 2), _sym("F_cart", 2), _sym("K_pneud", 2)
    name = "load_pressures_full" if dead else "load_pressures"
    return c.fn(name, {"q": q, "F_cart": F, "K_pneud": K},
                {"P": load_model.chamber_pressures(q, F, K, c.P, dead),
                 "f_pneu": load_model.static_joint_forces(q, F, c.P)})


def _gain_tuning(c):
    q, K, B = _sym("q", 2), _sym("K_cart", 2), _sym("B_cl", 2)
    C, Kcl, margins = tuning.gains(q, K, B, c.P)
    return c.fn("gain_tuning", {"q": q, "K_cart": K, "B_cl": B},
                {"C1": C[0], "C2": C[1], "C5": C[2], "C6": C[3], "K_cl1": Kcl[0], "K_cl2": Kcl[1],
                 "margins": margins})


def _cartesian_tuning(c):
    q, K, B, Kxy = _sym("q", 2), _sym("K_cart", 2), _sym("B_cl", 2), _sym("K_clxy", 1)
    Kcl, margins = tuning.cartesian_feasibility(q, K, B, Kxy, c.P)
    return c.fn("cartesian_tuning", {"q": q, "K_cart": K, "B_cl": B, "K_clxy": Kxy},
                {"K_cl1": Kcl[0], "K_cl2": Kcl[1], "margins": margins})


def _full_symbols():
    return (_sym("X", layout.CMF_STATE.size), _sym("U", layout.CM_INPUT.size), _sym("ref", layout.REF.size),
            _sym("sched", layout.SCHED.size), _sym("xi", layout.XI.size), _sym("sgn", 2),
            _sym("F_hat", layout.F_HAT.size))


def _cmf_rhs(c):
    X, u, _, _, _, sgn, F = _full_symbols()
    return c.fn("full_control_model_rhs", {"X": X, "u": u, "sgn": sgn, "F_cart": F},
                {"Xdot": cmf.rhs(X, u, c.P, sgn, F)})


def _full_virtual(c):
    X, U, ref, sched, xi, sgn, F = _full_symbols()
    d = bsf.derive(X, U, ref, sched, xi, sgn, c.P, F)
    return c.fn("full_virtual_controls", {"X": X, "ref": ref, "sched": sched, "sgn": sgn, "F_hat": F},
                {"F_star": d["F_star"], "dF_star": d["dF_star"], "e": d["e"], "de": d["de"]})


def _force_observer(c):
    meas, xi = _sym("meas", layout.MEAS.size), _sym("xi", layout.XI.size)
    F_hat, s_dot = ctl.force_observer(meas, xi, c.P)
    q, qdot = meas[layout.MEAS["q"]], meas[layout.MEAS["qdot"]]
    X = cmf.state_from_measurements(meas, c.P)
    n = observer.known_rate(q, qdot, cmf.joint_forces(X, c.P, cmf.coulomb_direction(X, c.P)), c.P)
    return c.fn("force_observer", {"meas": meas, "xi": xi},
                {"F_hat": F_hat, "s_dot": s_dot, "pi": observer.momentum(q, qdot, c.P), "n": n})


def _full_laws(c):
    X, U, ref, sched, xi, sgn, F = _full_symbols()
    d = bsf.derive(X, U, ref, sched, xi, sgn, c.P, F)
    return c.fn("full_laws", {"X": X, "ref": ref, "sched": sched, "xi": xi, "sgn": sgn, "F_hat": F},
                {"u": d["u"], "z_F": d["z_F"], "z_K": d["z_K"], "V": bsf.lyapunov(d, c.P),
                 "V_dot": bsf.lyapunov_rate(d, X, ref, xi, U, c.P), "V_dot_claimed": bsf.lyapunov_rate_claimed(d)})


def _cl_from_gains(c):
    q, C = _sym("q", 2), _sym("C", 4)
    K, B = tuning.closed_loop_from_gains(q, C, c.P)
    return c.fn("closed_loop_from_gains", {"q": q, "C": C}, {"K_cl": K, "B_cl": B})


def _joint_reference(c):
    jet = _sym("pos_jet", 2, 4)
    q0, q1, q2, q3 = reference_jet.joint_jet(jet, c.P)
    return c.fn("joint_reference", {"pos_jet": jet}, {"q_d": q0, "v_d": q1, "a_d": q2, "j_d": q3})


def _anti_windup(c):
    """The anti-windup stage (models/antiwindup.py hold), one SX function shared by every controller."""
    fn = getattr(c, "_anti_windup_fn", None)
    if fn is None:
        xi_rate, dq = _sym("xi_rate", layout.XI.size), _sym("dq_dxi", layout.QREQ.size, antiwindup.N_FORCE)
        q_req, q_sat, meas = _sym("q_req", layout.QREQ.size), _sym("q_sat", layout.QSAT.size), \
            _sym("meas", layout.MEAS.size)
        xi_dot, aw = antiwindup.hold(xi_rate, dq, q_req, q_sat, meas, c.P)
        fn = c._anti_windup_fn = c.fn("anti_windup", {"xi_rate": xi_rate, "dq_dxi": dq, "q_req": q_req,
                                                      "q_sat": q_sat, "meas": meas}, {"xi_dot": xi_dot, "aw": aw})
    return fn


def _controller(entry: controller_table.Controller):
    """The registry entry of one controller of the table: measurements + references -> voltages.

    The law (SX, no map) gives everything up to the requested chamber flows ``q_req`` (and
    their sensitivity ``dq_dxi`` to the force integrators, :func:`antiwindup.flow_sensitivity`);
    the inverse valve map, read from the ``valve_map`` input, turns them into the voltages ``U``
    and the flows ``q_sat`` the valves can deliver at the measured pressures; the anti-windup
    stage (``anti_windup``, :mod:`birthsim_models.antiwindup`) then holds the force integrators'
    rates where integrating would drive further into a valve's or a stroke's limit, and flags
    it (``aw``).
    """
    law = getattr(ctl, entry.law)

    def build(c):
        meas, ref = _sym("meas", layout.MEAS.size), _sym("ref", layout.REF.size)
        sched, xi = _sym("sched", layout.SCHED.size), _sym("xi", layout.XI.size)
        d = law(meas, ref, sched, xi, c.P, c.p)
        d["dq_dxi"] = antiwindup.flow_sensitivity(d["q_req"], xi)
        core = c.fn(entry.name + "_law", {"meas": meas, "ref": ref, "sched": sched, "xi": xi},
                    {name: d[name] for name in LAW_OUTPUTS})
        s = c.mx_inputs(meas=layout.MEAS.size, ref=layout.REF.size, sched=layout.SCHED.size, xi=layout.XI.size)
        out = dict(zip(LAW_OUTPUTS, core(s["meas"], s["ref"], s["sched"], s["xi"], s["p"]), strict=True))
        out["U"], out["q_sat"] = c.lookup.inverse(out["q_req"], s["meas"][layout.MEAS["P"]], *c.map_of(s))
        out["xi_dot"], out["aw"] = _anti_windup(c)(out["xi_dot"], out["dq_dxi"], out["q_req"], out["q_sat"],
                                                   s["meas"], s["p"])
        return ca.Function(entry.name, list(s.values()), [out[n] for n in CONTROLLER_OUTPUTS], list(s),
                           list(CONTROLLER_OUTPUTS))
    return build


# The outputs every controller law returns, in order, with their layouts (the C driver logs them).
CONTROLLER_OUTPUTS = {"U": layout.VOLTAGES, "xi_dot": layout.XI, "z": layout.Z, "u_AT": layout.U_AT,
                      "q_req": layout.QREQ, "q_sat": layout.QSAT, "gains": layout.GAINS, "F_hat": layout.F_HAT,
                      "aw": layout.AW}
# What a law gives (controllers.py; xi_dot before the anti-windup stage) and its flows' sensitivity to the force
# integrators; the inverse map adds U and q_sat, the anti-windup stage the held xi_dot and aw.
LAW_OUTPUTS = (*(n for n in CONTROLLER_OUTPUTS if n not in ("U", "q_sat", "aw")), "dq_dxi")


# The functions of the models; the controllers follow, one per entry of the controller table.
MODEL_SPECS: tuple[Spec, ...] = (
    Spec("fkm", "3, 10", "forward kinematics q -> pos", _fkm),
    Spec("ikm", "4, 10", "inverse kinematics pos -> q", _ikm),
    Spec("jacobian", "65", "J[i, j] = d pos_i / d q_j", _jacobian),
    Spec("passive_joints", "2", "theta1, theta3, theta5", _passive),
    Spec("workspace_margins", "2, 10", "strokes and arcsin domains, > 0 inside", _workspace),
    Spec("mass_matrix", "5 (derived), cf. 6", "M(q) from the point-mass Lagrangian", _mass),
    Spec("coriolis", "5 (derived), cf. 6", "C(q, qdot) from the Lagrangian", _coriolis),
    Spec("gravity", "5 (derived), cf. 9", "G(q) = dV/dq", _gravity),
    Spec("friction", "9", "Coulomb (smoothed sgn) + viscous", _friction),
    Spec("lugre_friction", "LuGre (Canudas de Wit et al. 1995), NOTES 6",
         "the plant's LuGre friction force and bristle rate (friction_lugre = 1)", _lugre_friction),
    Spec("lugre_bristle_update", "LuGre, exact for constant v (NOTES 6)",
         "bristle states after h at constant velocity (the plant step's split-off part)", _lugre_bristle_update),
    Spec("f_pneu", "8", "F_pneu_i and F_pext_i", _f_pneu),
    Spec("est_accel", "5, 8, 9 (without F_e)", "the acceleration the pressures explain, with its "
         "Jacobians: the Kalman estimator's prediction", _est_accel),
    Spec("k_pneu", "15", "pneumatic stiffness of both cylinders", _k_pneu),
    Spec("k_pneu_full", "15 with dead volumes", "pneumatic stiffness on the effective chamber lengths", _k_pneu_full),
    Spec("load_pressures", "5, 8, 15, 66 at rest", "chamber pressures holding a static force at the loaded pose "
         "with K_pneu = K_pneud (paper's control model)", lambda c: _load_pressures(c, False)),
    Spec("load_pressures_full", "5, 8, 15, 66 at rest, dead volumes", "the same on the effective chamber lengths "
         "(full-model controller)", lambda c: _load_pressures(c, True)),
    Spec("at_transform", "14", "chamber flows -> (q_mA2, q_mT2, q_mA1, q_mT1)", _at),
    Spec("at_inverse", "14", "(q_mA2, q_mT2, q_mA1, q_mT1) -> chamber flows", _at_inv),
    Spec("valve_flow", "3.4, Fig. 5", "valve map: voltages, pressures -> chamber flows", _valve_flow),
    Spec("valve_voltage", "3.4 (inverse)", "inverse map, saturated", _valve_voltage),
    Spec("plant_rhs", "5, 8-11", "plant state derivative with the valve map", _plant_rhs),
    Spec("plant_rhs_flows", "5, 8-11", "plant state derivative for given chamber flows", _plant_rhs_flows),
    Spec("plant_step", "5, 8-11", "one plant step (RK4, LuGre bristles split off), valve flows held over the step",
         _plant_step),
    Spec("plant_step_eq9", "5, 8-11, 9", "plant_step under eq. (9) friction only (friction_lugre = 0): the C "
         "driver's step of such a run", lambda c: _plant_step(c, "eq9")),
    Spec("plant_step_lugre", "5, 8-11, LuGre", "plant_step under LuGre friction only (friction_lugre = 1): the C "
         "driver's step of such a run", lambda c: _plant_step(c, "lugre")),
    Spec("plant_step_flows", "5, 8-11", "one plant step (RK4, LuGre bristles split off) for given chamber flows",
         _plant_step_flows),
    Spec("plant_energy", "-", "mechanical + pneumatic energy", _plant_energy),
    Spec("control_model_rhs", "13-21", "the strict-feedback control model", _cm_rhs),
    Spec("virtual_controls", "28, 44, App. A (derived)", "F*_pneu2, F*_pneu1 and their time derivatives", _virtual),
    Spec("backstepping_laws", "23-56 (derived)", "errors, real controls and Lyapunov function", _laws),
    Spec("gain_tuning", "63, 64, 67", "C1, C2, C5, C6 from K_cart, B_cl", _gain_tuning),
    Spec("closed_loop_from_gains", "60, 62", "K_cl, B_cl from the gains", _cl_from_gains),
    Spec("cartesian_tuning", "67 (full-model controller)", "K_cl from K_cart, feasibility of the full-model tuning",
         _cartesian_tuning),
    Spec("full_control_model_rhs", "5, 13-16 with dead volumes", "the full control model", _cmf_rhs),
    Spec("full_virtual_controls", "full-model design, step 2", "F*, dF*/dt and the Cartesian errors", _full_virtual),
    Spec("force_observer", "5, 66 (derived; De Luca, Mattone 2005)", "the external-force observer: F_hat, the "
         "rate of its state, the Cartesian momentum pi and its known rate n", _force_observer),
    Spec("anti_windup", "own (conditional integration, models/antiwindup.py)", "the force integrators' rates held "
         "where integrating would drive a saturated valve or a piston on its end stop further, and the flags",
         _anti_windup),
    Spec("full_laws", "full-model design, steps 1-4", "real controls, errors, Lyapunov function and its rate",
         _full_laws),
    Spec("joint_reference", "4, 22", "joint references and 3 derivatives from a Cartesian jet", _joint_reference),
    Spec("plant_mechanics_jacobian", "5, 9 (derived)", "d(qdot, qddot)/d(q, qdot) of the plant with the bristles "
         "held (exact; plant_step_imex uses its stiff part)", _plant_mechanics_jacobian),
    Spec("plant_imex_matrices", "5, 9 (derived)", "the stiff J and the inverse of W = I - gamma h J on the "
         "mechanical block (plant_step_imex)", _plant_imex_matrices),
    Spec("plant_step_imex", "5, 8-11", "one linearly implicit plant step (Rosenbrock W-method ROS34PW2, implicit in "
         "the mechanics, explicit in the chambers; LuGre bristles split off), valve flows held over the step",
         _plant_step_imex),
    Spec("plant_step_imex_eq9", "5, 8-11, 9", "plant_step_imex under eq. (9) friction only (friction_lugre = 0): "
         "the C driver's step of such a run", lambda c: _plant_step_imex(c, "eq9")),
)


def specs() -> tuple[Spec, ...]:
    """Every generated function: the models' and one per controller of the table (read now)."""
    return MODEL_SPECS + tuple(Spec(e.name, e.source, f"the {e.display} controller", _controller(e))
                               for e in controller_table.CONTROLLERS)


def build_all(lookup: valve_model.Lookup) -> list[tuple[Spec, ca.Function]]:
    c = Context(lookup)
    return [(s, s.build(c)) for s in specs()]
