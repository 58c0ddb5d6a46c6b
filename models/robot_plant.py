"""The pneumatic plant built from a robot file (issue 24, section 2): chambers, valves, friction, end stops, steps.

Input: a validated :class:`birthsim_models.robot.Robot` (the data of ``robots/NAME.toml``) and, for the valve
flows, the packed run-time maps of its valves (:mod:`.valve_data`; reading the map files is the loader's);
output: CasADi SX.  Pure: no I/O.  The mechanics are :mod:`.robot_dynamics` in the actuator coordinates of
:func:`.robot_kinematics.actuated` (the piston positions y, file order of the cylinders); everything below is
per cylinder and per chamber, with today's BirthSIM equations (``models/plant.py``, ``thermo.py``,
``dynamics.py``) written for any number of cylinders.

Parameters.  :func:`plant_params` is the robot's parameter table, one :class:`~birthsim_models.params.Param`
per number of the pneumatics, friction, stops and valves, named from the file's own names (``S_p_<cyl>``,
``F_c_<cyl>``, ``tau_<valve>``, ``P_s_<supply>``...), its default the file's value and its bounds the
schema's (:mod:`.robot`); :class:`Values` reads a vector of them by name (a symbolic vector: the generated
functions' input; None: the file's numbers as constants).  The geometry and the masses are in the mechanics
(:mod:`.robot_kinematics`, :mod:`.robot_dynamics`, constants of the file).  Parameters that are not keys of
a robot file: ``valve_gain`` (a plant-only scale of every map flow, today's ``valve_gain``), the control
model's ``ctl_k``, ``ctl_T``, ``ctl_v_sgn`` (today's; ctl_T defaults to the file's T_env, as paper s4) and
``friction_lugre_<cyl>`` (the file's ``friction`` as today's switch, so a sweep can change it).

State (:attr:`RobotPlant.state`, every name from the file; for BirthSIM today's order of ``layout.STATE``)::

    y_<c>, v_<c>                  piston positions (m) and velocities (m/s), every cylinder
    P_p_<c>, P_n_<c>              chamber pressures, absolute (Pa), cylinder by cylinder
    T_p_<c>, T_n_<c>              chamber temperatures (K)
    zb_<c>                        LuGre bristle deflections (m) of every cylinder (rate 0 under eq. 9, as today)
    s_<valve>                     spool positions (V), only with ``spool=True`` and for valves of tau > 0

Inputs: ``U_<valve>`` the valve voltages (V; 5 V closed), ``F_<coord>`` a force in the task coordinates
(N, N m), or the chamber mass flows ``q_p_<c>``, ``q_n_<c>`` (kg/s) for the ``*_flows`` forms.

Equations (paper's numbers; where the project's own derivation, said so):

- chambers, eq. (11), each a perfect-gas volume with convective heat exchange (:func:`chamber_rates`,
  today's ``thermo.chamber_rates``): the volume V = V0 + S max(l/2 +/- y, 0) with the file's dead volume
  (NOTES 1), the wall the barrel over the chamber length and the dead volume's equivalent length, both end
  faces and on the rod side the rod (NOTES 1; ``bore``, ``rod``, ``rod_shape`` of the file; without them the
  round bore and rod of the two areas, the project's choice, read only when heat_transfer > 0);
  the filling temperature T_m the supply's;
- the pneumatic force of eq. (8), F = P_p S_p - P_n S_n - P_atm (S_p - S_n), along each cylinder: in actuator
  coordinates the generalized force is F itself (the length is offset + y);
- friction per cylinder: eq. (9) with tanh(v / v_sgn) for sgn(v), or LuGre (Canudas de Wit et al. 1995,
  NOTES 6), today's ``dynamics.plant_friction``; end stops, a penalty spring-damper beyond +/- stroke/2
  (the project's, today's ``dynamics.end_stop_forces``);
- the mechanics M_y yddot + C_y ydot + G_y = f (eq. 5's form, the Lagrangian of the file's bodies,
  :mod:`.robot_dynamics`), f = the pneumatic forces minus friction plus the stops plus J_task^T F_task;
- valves: each chamber's flow is its valve's map at the valve's voltage and the chamber pressure (bilinear,
  clamped to the grid: today's ``valve.Lookup.baked`` forward), times ``valve_gain``; a ``chamber`` valve
  feeds one chamber, a ``5/3`` valve both chambers of its cylinder through its two maps at one voltage;
- spool lag (NOTES 1, first order ds/dt = (U - s) / tau): today's plant has no spool state (the rig model in
  ``codegen/c/birthsim_sense.c`` solves it exactly over a held interval); here either the same exact update
  (:func:`spool_update`, with the interval's mean that the plant receives) or, with ``spool=True``, states
  s_<valve> in the vector field.

Steps: :func:`rk4_step` (today's), :meth:`RobotPlant.split_step` (the bristles split off, Strang, today's
``plant.split_step``), :meth:`RobotPlant.imex_step` (the Rosenbrock W-method ROS34PW2 linearly implicit in
the mechanics, today's ``plant.imex_step``, its matrices for n cylinders).

The control model (:class:`ControlModel`): per cylinder the polytropic chambers (13) of constant temperature,
the A-T transform (14) and F_pneu, K_pneu of eqs. (15), (16), on the effective lengths with the dead volumes
(today's ``control_model_full``: dF/dt = 2 k r T q_mA / l - K v derived, not typed; ``dead=False``: the
paper's chambers without dead volume, eq. 13 as printed), with the file's full mechanics (M_y, C_y, G_y), the
friction of eq. (9) with the Coulomb direction given, the rod atmosphere (8).  The paper's reduced mechanics
(17), (18) are BirthSIM's simplifications and are not built from a file.

Checks (``tests/test_robot_plant.py``; ``python tests/test_robot_plant.py`` prints the numbers): BirthSIM's
state derivative (with the map and for given flows), split RK4 step, IMEX matrices and step, energy and full
control model equal today's at 300 seeded states, both friction laws, within 9e-15 of each element's range
(the paper's chambers of eqs. 13-16: exactly); along the plant, dE/dt is the power that enters (the flows'
enthalpy, the heat of eq. 11, friction, the task force) and each chamber's mass changes by its flow, to 5e-14
(three robots); the 1-DOF bench with closed chambers has
omega^2 = K / M, K = gamma (P_p S_p^2 / V_p + P_n S_n^2 / V_n), to 7e-16 from the eigenvalues and 6e-9 from a
free oscillation's period at five positions; the control model is the plant under its assumptions (three
robots, 3e-16); Jacobians agree with central differences to 2.2e-9; the arm with closed valves keeps its
energy to 6.3e-12 of itself over 10 s (RK4 at 0.2 ms, the drift falling 32-fold per halved step).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import control_model as cm
from . import robot as R
from . import robot_dynamics as RD
from . import robot_kinematics as RK
from . import valve_data as VD
from .dynamics import FRICTION_LAWS, _phi1, check_law
from .params import BY_NAME as _TODAY, Param
from .plant import IMEX_METHOD, Rosenbrock, rk4_step, rosenbrock_step

__all__ = ["ControlModel", "Names", "RobotPlant", "Values", "build", "functions", "map_lookup", "plant_params",
           "rk4_step", "spool_update"]

SIDES = R.CHAMBERS       # ("p", "n"): the piston side, the rod side


# ----------------------------------------------------------------------------- names
class Names:
    """An ordered list of element names with groups: ``index[name]``, ``groups[group]`` (a slice)."""

    def __init__(self, groups: list):
        self.names, self.groups = [], {}
        for g, names in groups:
            self.groups[g] = slice(len(self.names), len(self.names) + len(names))
            self.names += list(names)
        self.index = {n: i for i, n in enumerate(self.names)}
        if len(self.index) != len(self.names):
            raise ValueError("two elements of one layout have the same name")

    @property
    def size(self) -> int:
        return len(self.names)

    def __getitem__(self, key):
        return self.groups[key] if key in self.groups else self.index[key]


# ----------------------------------------------------------------------------- parameters
def _schema(section: str, key: str, variant: str = "") -> Param:
    return R.SECTION[section].keys_of(variant)[key].param


def _p(name, like: Param, default, source, doc=None) -> Param:
    return Param(name, like.unit, float(default), like.lo, like.hi, doc or like.doc, source)


def _wall(c: dict) -> tuple[float, float]:
    """(bore, rod perimeter) of a cylinder: the file's bore and rod (round: pi rod, square: 4 rod), or the round
    bore and rod of its two areas (the project's choice; only the heat exchange reads them)."""
    if "bore" in c:
        return c["bore"], (math.pi * c["rod"] if c["rod_shape"] == "round" else 4 * c["rod"])
    S_p, S_n = R.chamber_areas(c)
    return math.sqrt(4 * S_p / math.pi), math.pi * math.sqrt(4 * (S_p - S_n) / math.pi)


def plant_params(r: R.Robot) -> tuple[Param, ...]:
    """The robot's parameter table (module docstring): names from the file, defaults its values, the schema's
    bounds.  LuGre's numbers a cylinder under eq. (9) does not give default to today's (params.py: F_s the
    cylinder's F_c, v_s, sigma0, sigma1 of NOTES 6)."""
    f = r.file
    env = r.environment
    out = [_p(k, _schema("environment", k), env[k], f"{f} environment.{k}") for k in ("P_atm", "T_env", "r", "gamma")]
    for s, sup in r.supplies.items():
        out += [_p(f"P_s_{s}", _schema("supplies", "pressure"), sup["pressure"], f"{f} supplies.{s}.pressure"),
                _p(f"T_s_{s}", _schema("supplies", "temperature"), sup["temperature"],
                   f"{f} supplies.{s}.temperature")]
    for c, cyl in r.cylinders.items():
        src = f"{f} cylinders.{c}"
        S_p, S_n = R.chamber_areas(cyl)
        bore, perim = _wall(cyl)
        k = lambda key, t=cyl["type"]: _schema("cylinders", key, t)  # noqa: E731
        out += [_p(f"S_p_{c}", k("area_p"), S_p, f"{src}.area_p (or bore, rod)"),
                _p(f"S_n_{c}", k("area_n"), S_n, f"{src}.area_n (or bore, rod)"),
                _p(f"l_{c}", k("stroke"), cyl["stroke"], f"{src}.stroke"),
                _p(f"V0_p_{c}", k("dead_volume_p"), cyl["dead_volume_p"], f"{src}.dead_volume_p"),
                _p(f"V0_n_{c}", k("dead_volume_n"), cyl["dead_volume_n"], f"{src}.dead_volume_n"),
                _p(f"D_bore_{c}", k("bore"), bore, f"{src}.bore (or the round bore of area_p)"),
                Param(f"rod_perim_{c}", "m", perim, 0.0, 2.0, "rod perimeter (the rod side's wall, eq. 11)",
                      f"{src}.rod, rod_shape (or the round rod of area_p - area_n)"),
                _p(f"h_{c}", k("heat_transfer"), cyl["heat_transfer"], f"{src}.heat_transfer"),
                _p(f"F_c_{c}", k("F_c"), cyl["F_c"], f"{src}.F_c"),
                _p(f"F_v_{c}", k("F_v"), cyl["F_v"], f"{src}.F_v"),
                _p(f"v_sgn_{c}", k("v_sgn"), cyl["v_sgn"], f"{src}.v_sgn"),
                _p(f"F_s_{c}", k("F_s"), cyl.get("F_s", cyl["F_c"]), f"{src}.F_s (absent: F_c)"),
                _p(f"v_s_{c}", k("v_s"), cyl.get("v_s", _TODAY["v_s"].default), f"{src}.v_s (absent: NOTES 6)"),
                _p(f"sigma0_{c}", k("sigma0"), cyl.get("sigma0", _TODAY["sigma0"].default),
                   f"{src}.sigma0 (absent: NOTES 6)"),
                _p(f"sigma1_{c}", k("sigma1"), cyl.get("sigma1", _TODAY["sigma1"].default),
                   f"{src}.sigma1 (absent: NOTES 6)"),
                _p(f"k_stop_{c}", k("k_stop"), cyl["k_stop"], f"{src}.k_stop"),
                _p(f"b_stop_{c}", k("b_stop"), cyl["b_stop"], f"{src}.b_stop"),
                Param(f"friction_lugre_{c}", "-", FRICTION_LAWS[cyl["friction"]], 0.0, 1.0,
                      "plant friction law of the cylinder (a switch): 0 = eq. (9), 1 = LuGre", f"{src}.friction",
                      choices=(0.0, 1.0))]
    for v, val in r.valves.items():
        out.append(_p(f"tau_{v}", _schema("valves", "tau", val["type"]), val["tau"], f"{f} valves.{v}.tau"))
    t = _TODAY
    out += [Param("valve_gain", t["valve_gain"].unit, t["valve_gain"].default, t["valve_gain"].lo,
                  t["valve_gain"].hi, t["valve_gain"].doc, t["valve_gain"].source),
            Param("ctl_k", t["ctl_k"].unit, t["ctl_k"].default, t["ctl_k"].lo, t["ctl_k"].hi, t["ctl_k"].doc,
                  t["ctl_k"].source),
            Param("ctl_T", t["ctl_T"].unit, env["T_env"], t["ctl_T"].lo, t["ctl_T"].hi, t["ctl_T"].doc,
                  f"{f} environment.T_env (paper s4)"),
            Param("ctl_v_sgn", t["ctl_v_sgn"].unit, t["ctl_v_sgn"].default, t["ctl_v_sgn"].lo, t["ctl_v_sgn"].hi,
                  t["ctl_v_sgn"].doc, t["ctl_v_sgn"].source)]
    return tuple(out)


class Values:
    """The entries of a robot's parameter vector by name: ``P["F_c_1"]``.  ``p`` None: the table's defaults
    (constants); else a (n x 1) SX/DM vector in the table's order."""

    def __init__(self, table: tuple, p=None):
        self.table = table
        self.index = {q.name: i for i, q in enumerate(table)}
        if p is None:
            p = ca.DM([q.default for q in table])
        if p.shape != (len(table), 1):
            raise ValueError(f"parameter vector must be {len(table)}x1, got {p.shape}")
        self.p = p

    def __getitem__(self, name: str):
        try:
            return self.p[self.index[name]]
        except KeyError:
            raise KeyError(f"unknown parameter {name!r} of this robot") from None

    def defaults(self) -> np.ndarray:
        return np.array([q.default for q in self.table])


# ----------------------------------------------------------------------------- valves
def map_lookup(vector, name: str = "vmap") -> ca.Function:
    """The forward map of one packed map vector (:mod:`.valve_data`): (u, p) -> q_m (kg/s), bilinear in the
    table, both inputs clamped to its grid; the arithmetic of today's ``valve.Lookup.baked`` per chamber."""
    d = VD.unpack(vector)
    h = d["header"]
    modes = {"lookup_mode": ["exact" if h[f"mode_{n}"] == VD.LOOKUP_UNIFORM else "binary" for n in ("U", "P")]}
    table2 = ca.interpolant(f"{name}_table2", "linear", [d["U"].tolist(), d["P"].tolist()],
                            d["Q"].reshape(-1).tolist(), modes)
    u, p = ca.SX.sym("u"), ca.SX.sym("p")
    clamp = lambda x, lo, hi: ca.fmin(ca.fmax(x, float(h[lo])), float(h[hi]))  # noqa: E731
    return ca.Function(name, [u, p], [table2(ca.vertcat(clamp(u, "U_lo", "U_hi"), clamp(p, "P_lo", "P_hi")))],
                       ["u", "p"], ["q_m"])


def spool_update(s, U, dt, tau):
    """(s after dt, the mean over dt) of the spool ds/dt = (U - s) / tau at a held set-point U, solved exactly
    (NOTES 1; today's rig model, codegen/c/birthsim_sense.c): s + (U - s)(1 - a), a = exp(-dt / tau); mean
    U + (s - U)(tau / dt)(1 - a).  tau = 0: (U, U)."""
    a = ca.exp(-dt / ca.fmax(tau, 1e-300))
    m = ca.if_else(tau > 0, (tau / dt) * (1 - a), 0)
    return ca.if_else(tau > 0, U + (s - U) * a, U), U + (s - U) * m


# ----------------------------------------------------------------------------- the plant
@dataclass
class RobotPlant:
    """The plant of one robot (:func:`build`); every method returns SX of its arguments and ``P`` (:class:`Values`)."""
    robot: R.Robot
    kin: RK.Kinematics
    table: tuple
    state: Names
    inputs: Names
    flows: Names
    force: Names
    spool: bool
    mech: ca.Function                     # (y, yd) -> (M_y, C_y ydot, G_y, J_task, V)
    lookups: dict | None

    @property
    def cylinders(self) -> list:
        return list(self.robot.cylinders)

    @property
    def n(self) -> int:
        return len(self.robot.cylinders)

    def params(self, p=None) -> Values:
        return Values(self.table, p)

    def chambers(self):
        """[(cylinder, side)] in the state's order of pressures (P_p_1, P_n_1, P_p_2, ...)."""
        return [(c, s) for c in self.cylinders for s in SIDES]

    def valve_of(self, c: str, side: str) -> tuple[str, str]:
        """(valve name, map key) feeding a chamber."""
        for v, val in self.robot.valves.items():
            if val["cylinder"] != c:
                continue
            if val["type"] == "chamber" and val["chamber"] == side:
                return v, "map"
            if val["type"] == "5/3":
                return v, f"map_{side}"
        raise KeyError(f"no valve feeds chamber {side} of cylinder {c}")      # the validator refuses this

    def spooled(self) -> list:
        """The valves with a spool state (``spool=True``, tau > 0 in the file)."""
        return [v for v, val in self.robot.valves.items() if self.spool and val["tau"] > 0]

    # --- pieces
    def chamber_geometry(self, y, v, P: Values):
        """Volumes (m^3), their rates (m^3/s), convective surfaces (m^2), chamber order; NOTES 1 (thermo.py)."""
        V, dV, S = [], [], []
        for i, c in enumerate(self.cylinders):
            l = P[f"l_{c}"]
            for side, sgn in (("p", 1), ("n", -1)):
                A, V0 = P[f"S_{side}_{c}"], P[f"V0_{side}_{c}"]
                L = l / 2 + sgn * y[i]
                Lc = ca.fmax(L, 0)
                V.append(V0 + A * Lc)
                dV.append(ca.if_else(L > 0, sgn * A * v[i], 0))
                wall = ca.pi * P[f"D_bore_{c}"] * (Lc + V0 / A) + 2 * A
                if side == "n":
                    wall = wall + P[f"rod_perim_{c}"] * Lc
                S.append(wall)
        return V, dV, S

    def chamber_rates(self, c, Pc, Tc, V, dV, S_conv, qm, P: Values):
        """dP/dt and dT/dt of eq. (11) for one chamber of cylinder ``c`` (its supply's T_s, its h)."""
        g = P["gamma"]
        Tm = ca.if_else(qm > 0, P[f"T_s_{self.robot.cylinders[c]['supply']}"], Tc)
        heat = P[f"h_{c}"] * S_conv * (P["T_env"] - Tc)
        dP = g / V * (P["r"] * Tm * qm - Pc * dV) + (g - 1) / V * heat
        dT = Tc / (Pc * V) * ((1 - g) * dV * Pc + P["r"] * (g * Tm - Tc) * qm + heat * (g - 1))
        return dP, dT

    def pneumatic_forces(self, Pch, P: Values):
        """F_pneu_c - F_pext_c of eqs. (8), (9) per cylinder (N)."""
        out = []
        for i, c in enumerate(self.cylinders):
            F = Pch[2 * i] * P[f"S_p_{c}"] - Pch[2 * i + 1] * P[f"S_n_{c}"]
            out.append(F - P["P_atm"] * (P[f"S_p_{c}"] - P[f"S_n_{c}"]))
        return ca.vertcat(*out)

    def _lugre(self, c, v, z, P: Values):
        g = P[f"F_c_{c}"] + (P[f"F_s_{c}"] - P[f"F_c_{c}"]) * ca.exp(-(v / P[f"v_s_{c}"]) ** 2)
        dz = v - P[f"sigma0_{c}"] * ca.fabs(v) * z / g
        return dz, P[f"sigma0_{c}"] * z + P[f"sigma1_{c}"] * dz + P[f"F_v_{c}"] * v, g

    def _switch(self, c, law, lugre, eq9, P: Values):
        check_law(law)
        if law == "eq9":
            return eq9
        if law == "lugre":
            return lugre
        return ca.if_else(P[f"friction_lugre_{c}"] > 0.5, lugre, eq9)

    def friction(self, v, zb, P: Values, law: str | None = None):
        """Per cylinder: eq. (9) (Coulomb with tanh(v / v_sgn) + viscous) or LuGre; ``law`` None: each cylinder's
        friction_lugre_<c> picks (the file's ``friction``); "eq9"/"lugre": that law for every cylinder."""
        out = []
        for i, c in enumerate(self.cylinders):
            eq9 = P[f"F_c_{c}"] * ca.tanh(v[i] / P[f"v_sgn_{c}"]) + P[f"F_v_{c}"] * v[i]
            lugre = self._lugre(c, v[i], zb[i], P)[1] if law != "eq9" else None
            out.append(self._switch(c, law, lugre, eq9, P))
        return ca.vertcat(*out)

    def bristle_rate(self, v, zb, P: Values, law: str | None = None):
        """LuGre's dz/dt per cylinder; 0 under eq. (9)."""
        out = []
        for i, c in enumerate(self.cylinders):
            lugre = self._lugre(c, v[i], zb[i], P)[0] if law != "eq9" else None
            out.append(self._switch(c, law, lugre, ca.SX(0), P))
        return ca.vertcat(*out)

    def bristle_update(self, v, zb, tau, P: Values, law: str | None = None):
        """The bristles after ``tau`` at constant velocity, exact (today's dynamics.lugre_bristle_update)."""
        if law == "eq9":
            return zb
        out = []
        for i, c in enumerate(self.cylinders):
            g = self._lugre(c, v[i], zb[i], P)[2]
            s = P[f"sigma0_{c}"] * ca.fabs(v[i]) * tau / g
            z = zb[i] * ca.exp(-s) + v[i] * tau * _phi1(s)
            out.append(z if law == "lugre" else ca.if_else(P[f"friction_lugre_{c}"] > 0.5, z, zb[i]))
        return ca.vertcat(*out)

    def end_stops(self, y, v, P: Values):
        """Penalty spring-damper beyond y = +/- stroke/2 (N; the project's, today's dynamics.end_stop_forces)."""
        out = []
        for i, c in enumerate(self.cylinders):
            l = P[f"l_{c}"]
            pen = ca.fmax(y[i] - l / 2, 0) + ca.fmin(y[i] + l / 2, 0)
            contact = ca.if_else(pen != 0, 1, 0)
            out.append(-P[f"k_stop_{c}"] * pen - P[f"b_stop_{c}"] * v[i] * contact)
        return ca.vertcat(*out)

    def acceleration(self, y, v, Pch, F_task, zb, P: Values, law=None):
        """yddot = M_y^-1 (f - C_y ydot - G_y), f = pneumatic (8) - friction + stops + J_task^T F_task (eq. 5)."""
        M, C, G, J, _ = self.mech(y, v)
        f = self.pneumatic_forces(Pch, P) + self.end_stops(y, v, P) - self.friction(v, zb, P, law)
        if F_task is not None:
            f = f + J.T @ F_task
        return ca.solve(M, f - C - G)

    # --- the vector field
    def split(self, x):
        X = self.state
        return tuple(x[X[g]] for g in ("y", "v", "P", "T", "zb"))

    def rhs_flows(self, x, qm, F_task, P: Values, bristles: bool = True, law: str | None = None, dspool=None):
        """dx/dt for the chamber mass flows ``qm`` (kg/s, chamber order): today's plant.rhs_flows, any robot.
        ``bristles=False``: their rates 0 (the held field of the split step); ``dspool``: the spool rates."""
        y, v, Pch, Tch, zb = self.split(x)
        a = self.acceleration(y, v, Pch, F_task, zb, P, law)
        V, dV, S = self.chamber_geometry(y, v, P)
        dP, dT = [], []
        for k, (c, _) in enumerate(self.chambers()):
            p_, t_ = self.chamber_rates(c, Pch[k], Tch[k], V[k], dV[k], S[k], qm[k], P)
            dP.append(p_)
            dT.append(t_)
        dz = self.bristle_rate(v, zb, P, law) if bristles else ca.DM.zeros(self.n)
        parts = [v, a, *dP, *dT, dz]
        ns = len(self.spooled())
        if ns:
            parts.append(dspool if dspool is not None else ca.DM.zeros(ns))
        return ca.vertcat(*parts)

    def valve_flows(self, U, Pch, P: Values, lookups: dict | None = None):
        """The chamber mass flows (kg/s) of the maps at the valves' voltages ``U`` (valve order), times
        valve_gain.  ``lookups``: {valve: {map key: (u, p) -> q}} (:func:`map_lookup` of each map)."""
        lookups = lookups if lookups is not None else self.lookups
        if lookups is None:
            raise ValueError(f"{self.robot.file}: the plant has no valve maps (build(..., maps=...))")
        vi = {v: i for i, v in enumerate(self.robot.valves)}
        out = []
        for k, (c, side) in enumerate(self.chambers()):
            v, key = self.valve_of(c, side)
            out.append(P["valve_gain"] * lookups[v][key](U[vi[v]], Pch[k]))
        return ca.vertcat(*out)

    def rhs(self, x, U, F_task, P: Values, law: str | None = None, lookups: dict | None = None):
        """dx/dt with the valves' maps: the flows at the voltages (or, with spool states, at the spools)."""
        Ueff, ds = U, None
        sp = self.spooled()
        if sp:
            s = x[self.state["s"]]
            vi = {v: i for i, v in enumerate(self.robot.valves)}
            Ueff = ca.vertcat(*[s[sp.index(v)] if v in sp else U[i] for v, i in vi.items()])
            ds = ca.vertcat(*[(U[vi[v]] - s[j]) / P[f"tau_{v}"] for j, v in enumerate(sp)])
        qm = self.valve_flows(Ueff, x[self.state["P"]], P, lookups)
        return self.rhs_flows(x, qm, F_task, P, law=law, dspool=ds)

    # --- steps
    def with_bristles(self, x, zb):
        s = self.state["zb"]
        return ca.vertcat(x[:s.start], zb, x[s.stop:])

    def split_step(self, f_held, x, h, P: Values, law=None):
        """One step, the bristles split off (Strang): exact over h/2, RK4 of the held field over h, exact over
        h/2 (today's plant.split_step, which says why)."""
        upd = lambda x_, tau: self.bristle_update(x_[self.state["v"]], x_[self.state["zb"]], tau, P, law)  # noqa
        x = self.with_bristles(x, upd(x, h / 2))
        x = rk4_step(f_held, x, h)
        return self.with_bristles(x, upd(x, h / 2))

    def stiff_jacobian(self, x, P: Values, law=None):
        """(A_q, A_v) = M_y^-1 d f_s / d(y, v), f_s = stops - friction (bristles held): today's plant.stiff_jacobian.
        Derived by CasADi on fresh symbols and called as a Function (``x`` may be any expression)."""
        n = self.n
        ys, vs, zs, ps = (ca.SX.sym(k, m) for k, m in (("y", n), ("v", n), ("z", n), ("p", len(self.table))))
        Ps = self.params(ps)
        f_s = self.end_stops(ys, vs, Ps) - self.friction(vs, zs, Ps, law)
        M = self.mech(ys, vs)[0]
        fn = ca.Function("stiff", [ys, vs, zs, ps],
                         [ca.solve(M, ca.jacobian(f_s, ys)), ca.solve(M, ca.jacobian(f_s, vs))])
        y, v, _, _, zb = self.split(x)
        return tuple(fn(y, v, zb, P.p))

    def imex_matrices(self, x, h, P: Values, method: Rosenbrock = IMEX_METHOD, law=None):
        """(J, W^-1) on the mechanical block (2n x 2n), W = I - gamma h J, J = [[0, I], [A_q, A_v]]; W^-1 by
        blocks with S = I - g A_v - g^2 A_q (n x n): today's plant.imex_matrices for n cylinders."""
        A_q, A_v = self.stiff_jacobian(x, P, law)
        n = self.n
        g = method.gamma * h
        eye, zero = ca.SX.eye(n), ca.SX.zeros(n, n)
        S_inv = ca.inv(eye - g * A_v - g ** 2 * A_q)
        J = ca.vertcat(ca.horzcat(zero, eye), ca.horzcat(A_q, A_v))
        W_inv = ca.vertcat(ca.horzcat(eye + g ** 2 * S_inv @ A_q, g * S_inv), ca.horzcat(g * S_inv @ A_q, S_inv))
        return J, W_inv

    def imex_step(self, f_held, x, h, P: Values, method: Rosenbrock = IMEX_METHOD, law=None):
        """One linearly implicit step (today's plant.imex_step: implicit in (y, v), explicit in the chambers),
        the bristles split off as in :meth:`split_step`."""
        upd = lambda x_, tau: self.bristle_update(x_[self.state["v"]], x_[self.state["zb"]], tau, P, law)  # noqa
        x = self.with_bristles(x, upd(x, h / 2))
        J, W_inv = self.imex_matrices(x, h, P, method, law)
        x = rosenbrock_step(method, f_held, J, W_inv, x, h)
        return self.with_bristles(x, upd(x, h / 2))

    # --- energy
    def energy(self, x, P: Values):
        """Kinetic + gravity + the gas's internal energy P V / (gamma - 1) + the atmosphere on the rods (J):
        conserved without friction, heat exchange and flow (today's plant.energy, any robot)."""
        y, v, Pch, _, _ = self.split(x)
        M, _, _, _, Vg = self.mech(y, v)
        V, _, _ = self.chamber_geometry(y, v, P)
        gas = sum(Pch[k] * V[k] / (P["gamma"] - 1) for k in range(2 * self.n))
        atm = sum(P["P_atm"] * (P[f"S_p_{c}"] - P[f"S_n_{c}"]) * y[i] for i, c in enumerate(self.cylinders))
        return 0.5 * v.T @ M @ v + Vg + gas + atm


def build(r: R.Robot, spool: bool = False, maps: dict | None = None) -> RobotPlant:
    """The plant of a robot: its actuator-coordinate mechanics, the layouts named from the file.  ``maps``:
    {map file name as in the file: packed vector} (the loader reads them); None: the ``*_flows`` forms only."""
    kin = RK.actuated(r)
    cyl = list(r.cylinders)
    n = len(cyl)
    yd = ca.SX.sym("yd", n)
    mech = ca.Function("mech", [kin.s, yd], [RD.mass_matrix(kin), RD.coriolis(kin, yd), RD.gravity(kin),
                                             kin.task_jacobian(), RD.potential(kin)])
    groups = [("y", [f"y_{c}" for c in cyl]), ("v", [f"v_{c}" for c in cyl]),
              ("P", [f"P_{s}_{c}" for c in cyl for s in SIDES]), ("T", [f"T_{s}_{c}" for c in cyl for s in SIDES]),
              ("zb", [f"zb_{c}" for c in cyl])]
    sp = [v for v, val in r.valves.items() if spool and val["tau"] > 0]
    if sp:
        groups.append(("s", [f"s_{v}" for v in sp]))
    lookups = None
    if maps is not None:
        cache: dict = {}
        lookups = {}
        for v, val in r.valves.items():
            lookups[v] = {}
            for key in (("map",) if val["type"] == "chamber" else ("map_p", "map_n")):
                name = val[key]
                if name not in cache:
                    cache[name] = map_lookup(maps[name], f"vmap{len(cache)}")
                lookups[v][key] = cache[name]
    return RobotPlant(r, kin, plant_params(r), Names(groups), Names([("U", [f"U_{v}" for v in r.valves])]),
                      Names([("q", [f"q_{s}_{c}" for c in cyl for s in SIDES])]),
                      Names([("F", [f"F_{t}" for t in r.task["coordinates"]])]), spool, mech, lookups)


# ----------------------------------------------------------------------------- the control model
class ControlModel:
    """The control model of a robot (module docstring): state (y_c, v_c, F_pneu_c, K_pneu_c), input
    (q_mA_c, q_mT_c) per cylinder, measurements (y_c, v_c, P_p_c, P_n_c); ``dead``: the dead volumes in the
    chambers (today's control_model_full) or not (the paper's eq. 13)."""

    def __init__(self, plant: RobotPlant, dead: bool = True):
        self.plant, self.dead = plant, dead
        cyl = plant.cylinders
        self.state = Names([("q", [f"y_{c}" for c in cyl]), ("qdot", [f"v_{c}" for c in cyl]),
                            ("F", [f"F_pneu_{c}" for c in cyl]), ("K", [f"K_pneu_{c}" for c in cyl])])
        self.input = Names([("u", [f"{k}_{c}" for c in cyl for k in ("q_mA", "q_mT")])])
        self.meas = Names([("q", [f"y_{c}" for c in cyl]), ("qdot", [f"v_{c}" for c in cyl]),
                           ("P", [f"P_{s}_{c}" for c in cyl for s in SIDES])])

    def cylinder(self, c, P: Values):
        """(S_p, S_n, l, dead lengths or None) of a cylinder (control_model_full.dead_lengths)."""
        S_p, S_n, l = P[f"S_p_{c}"], P[f"S_n_{c}"], P[f"l_{c}"]
        dead = (P[f"V0_p_{c}"] / S_p, P[f"V0_n_{c}"] / S_n) if self.dead else None
        return S_p, S_n, l, dead

    def coulomb_direction(self, X, P: Values):
        """sgn(v_c) smoothed: tanh(v_c / ctl_v_sgn)."""
        return ca.tanh(X[self.state["qdot"]] / P["ctl_v_sgn"])

    def mechanics(self, X, P: Values, sgn, F_task=None):
        """yddot = M_y^-1 (F_pneu - F_pext - D - C_y ydot - G_y + J^T F_task): eq. (5) full, friction (9) with
        the Coulomb direction ``sgn`` given (held when differentiated)."""
        y, v, F = (X[self.state[g]] for g in ("q", "qdot", "F"))
        M, C, G, J, _ = self.plant.mech(y, v)
        f = []
        for i, c in enumerate(self.plant.cylinders):
            Fext = P["P_atm"] * (P[f"S_p_{c}"] - P[f"S_n_{c}"])
            f.append(F[i] - Fext - (P[f"F_c_{c}"] * sgn[i] + P[f"F_v_{c}"] * v[i]))
        f = ca.vertcat(*f)
        if F_task is not None:
            f = f + J.T @ F_task
        return ca.solve(M, f - C - G)

    def rhs(self, X, U, P: Values, sgn, F_task=None):
        """dX/dt: the mechanics; per cylinder dF/dt, dK/dt of eq. (16), derived (control_model.pneumatic_FK_rates)."""
        y, v, F, K = (X[self.state[g]] for g in ("q", "qdot", "F", "K"))
        a = self.mechanics(X, P, sgn, F_task)
        rT = P["r"] * P["ctl_T"]
        dF, dK = [], []
        for i, c in enumerate(self.plant.cylinders):
            S_p, S_n, l, dead = self.cylinder(c, P)
            f_, k_ = cm.pneumatic_FK_rates(y[i], v[i], F[i], K[i], U[2 * i], U[2 * i + 1], S_p, S_n, l, P["ctl_k"],
                                           rT, dead)
            dF.append(f_)
            dK.append(k_)
        Xdot = ca.vertcat(v, a, *dF, *dK)
        if isinstance(U, ca.SX) and U.is_valid_input():                  # checked for a symbolic U
            q_mT = ca.vertcat(*[U[2 * i + 1] for i in range(self.plant.n)])
            if ca.depends_on(Xdot[self.state["qdot"]], U) or ca.depends_on(Xdot[self.state["F"]], q_mT):
                raise AssertionError("the control model is not in strict-feedback form")
        return Xdot

    def state_from_measurements(self, meas, P: Values):
        """X from y, v and the chamber pressures: F_pneu of eq. (8), K_pneu of eq. (15) (effective lengths)."""
        y, v, Pch = (meas[self.meas[g]] for g in ("q", "qdot", "P"))
        F, K = [], []
        for i, c in enumerate(self.plant.cylinders):
            S_p, S_n, l, dead = self.cylinder(c, P)
            F.append(cm.f_pneu(Pch[2 * i], Pch[2 * i + 1], S_p, S_n))
            K.append(cm.k_pneu(y[i], Pch[2 * i], Pch[2 * i + 1], S_p, S_n, l, P["ctl_k"], dead))
        return ca.vertcat(y, v, *F, *K)

    def chamber_flows(self, y, U, P: Values):
        """The chamber flows (q_p_c, q_n_c) of the A-T inputs: the inverse of eq. (14)."""
        out = []
        for i, c in enumerate(self.plant.cylinders):
            _, _, l, dead = self.cylinder(c, P)
            out += list(cm.at_inverse(y[i], U[2 * i], U[2 * i + 1], l, dead))
        return ca.vertcat(*out)

    def at_transform(self, y, q, P: Values):
        """(q_mA_c, q_mT_c) of the chamber flows: eq. (14)."""
        out = []
        for i, c in enumerate(self.plant.cylinders):
            _, _, l, dead = self.cylinder(c, P)
            out += list(cm.at_transform(y[i], q[2 * i], q[2 * i + 1], l, dead))
        return ca.vertcat(*out)


# ----------------------------------------------------------------------------- named functions
def functions(pl: RobotPlant, law: str | None = None, control_dead: bool = True) -> dict:
    """The plant's and the control model's functions as CasADi Functions (SX), inputs and outputs named, the
    robot's parameter vector ``p`` an input (:func:`plant_params`' order), the maps built in (``build(maps=)``):

    - ``plant_rhs`` (x, U, F_task, p) -> xdot; ``plant_rhs_flows`` (x, q_m, F_task, p) -> xdot;
    - ``plant_step`` (x, U, F_task, h, p) -> x_next: :meth:`RobotPlant.split_step` with the chamber flows read
      from the maps once, at the step's start, and held (today's plant_step); the spool states, when there
      are any, by :func:`spool_update` exactly over h (the flows of the step read at the spools' start);
    - ``plant_step_flows`` (x, q_m, F_task, h, p); ``plant_step_imex`` (x, U, F_task, h, p), the same with
      :meth:`RobotPlant.imex_step`; ``plant_energy`` (x, p) -> E;
    - ``control_rhs`` (X, u, sgn, F_task, p) -> Xdot, ``control_state`` (meas, p) -> X,
      ``control_chamber_flows`` (y, u, p) -> q_m, ``control_at`` (y, q_m, p) -> u (eq. 14).

    ``law`` as in :meth:`RobotPlant.friction`.  The element names are the layouts' (``pl.state.names``...)."""
    n, ns = pl.n, len(pl.spooled())
    x, U, F = ca.SX.sym("x", pl.state.size), ca.SX.sym("U", pl.inputs.size), ca.SX.sym("F_task", pl.force.size)
    qm, h, p = ca.SX.sym("q_m", 2 * n), ca.SX.sym("h"), ca.SX.sym("p", len(pl.table))
    P = pl.params(p)
    out = {}

    def fn(name, ins, outs):
        out[name] = ca.Function(name, [v for _, v in ins], [v for _, v in outs], [k for k, _ in ins],
                                [k for k, _ in outs])

    fn("plant_rhs", [("x", x), ("U", U), ("F_task", F), ("p", p)], [("xdot", pl.rhs(x, U, F, P, law))])
    fn("plant_rhs_flows", [("x", x), ("q_m", qm), ("F_task", F), ("p", p)],
       [("xdot", pl.rhs_flows(x, qm, F, P, law=law))])
    fn("plant_energy", [("x", x), ("p", p)], [("E", pl.energy(x, P))])

    def held(q0):
        return lambda x_: pl.rhs_flows(x_, q0, F, P, bristles=False, law=law)

    def with_spools(x_next):
        if not ns:
            return x_next
        sl, sp = pl.state["s"], pl.spooled()
        vi = {v: i for i, v in enumerate(pl.robot.valves)}
        s_new = [spool_update(x[sl][j], U[vi[v]], h, P[f"tau_{v}"])[0] for j, v in enumerate(sp)]
        return ca.vertcat(x_next[:sl.start], *s_new, x_next[sl.stop:])

    step_flows = pl.split_step(held(qm), x, h, P, law)
    fn("plant_step_flows", [("x", x), ("q_m", qm), ("F_task", F), ("h", h), ("p", p)], [("x_next", step_flows)])
    if pl.lookups is not None:
        sp = pl.spooled()
        vi = {v: i for i, v in enumerate(pl.robot.valves)}
        Ueff = ca.vertcat(*[x[pl.state["s"]][sp.index(v)] if v in sp else U[i] for v, i in vi.items()]) \
            if sp else U
        q0 = pl.valve_flows(Ueff, x[pl.state["P"]], P)
        fn("plant_step", [("x", x), ("U", U), ("F_task", F), ("h", h), ("p", p)],
           [("x_next", with_spools(pl.split_step(held(q0), x, h, P, law)))])
        fn("plant_step_imex", [("x", x), ("U", U), ("F_task", F), ("h", h), ("p", p)],
           [("x_next", with_spools(pl.imex_step(held(q0), x, h, P, law=law)))])
    c = ControlModel(pl, dead=control_dead)
    X, u, sgn = ca.SX.sym("X", c.state.size), ca.SX.sym("u", c.input.size), ca.SX.sym("sgn", n)
    meas, y = ca.SX.sym("meas", c.meas.size), ca.SX.sym("y", n)
    fn("control_rhs", [("X", X), ("u", u), ("sgn", sgn), ("F_task", F), ("p", p)],
       [("Xdot", c.rhs(X, u, P, sgn, F))])
    fn("control_state", [("meas", meas), ("p", p)], [("X", c.state_from_measurements(meas, P))])
    fn("control_chamber_flows", [("y", y), ("u", u), ("p", p)], [("q_m", c.chamber_flows(y, u, P))])
    fn("control_at", [("y", y), ("q_m", qm), ("p", p)], [("u", c.at_transform(y, qm, P))])
    return out
