"""The closed loop linearized at a pose: plant, controller and the zero-order hold, one control period.

The project's own construction (not in the paper): it composes the registry's functions (the
plant of eqs. 5, 8-11, the controllers of sections 5 and 7 and of models/backstepping_full.py,
the valve map of section 3.4, the kinematics of eqs. 3 and 65) and differentiates them; it adds
no equation of its own.

What is linearized.  The loop the simulator runs (:mod:`birthsim.sim`, ideal sensing: the
controller sees the exact positions, velocities and pressures) is, over one control period T,
a discrete-time map of the plant state x (layout ``state``) and the controller state xi
(layout ``xi``: the two force-loop integrators and the external-force observer)::

    U_k, q_k, xi_dot_k = controller(meas(x_k), ref, sched, xi_k)   (the law, then the inverse valve map)
    x_k+1  = n RK4 steps of the plant (n = T / dt_plant), U_k and F_k held, the valve flows read
             at the start of each step (as ``plant_step`` reads them)
    xi_k+1 = xi_k + T xi_dot_k                                     (the simulator's update of xi)

built from the registry's own functions (the controller of the table with its inverse valve map
appended, ``plant_step_flows``, ``valve_flow``, ``fkm``, ``jacobian``; each with the run's valve
map built in, :func:`birthsim.symbolic.for_map`), so the 1 ms zero-order hold is in it exactly:
the voltages and the force held over the period.  CasADi's algorithmic derivatives of that map
give

    z_k+1 = A z_k + B F_k,    y_k = C z_k,     z = (x, xi) - (x*, xi*),  F = F_cart - F0,

with y = the end-effector position (x_c, y_c) and velocity J(q) qdot; the input is the
Cartesian external force (F_ex, F_ey) at O2 (layout ``force``), held over each period as the
simulator holds it.  :meth:`Linearization.ss` exports it as a ``python-control`` StateSpace with
dt = T.

The valve chain.  The controller's inverse map turns the requested flows q_k into voltages U_k,
the plant's map turns U_k back into flows; with one map file for both (the default, and
required here) the chain is the identity up to the tables' bilinear mismatch, and the map
differentiated here takes it as exact: the flow of each step is

    valve_gain q_k + (valve_flow(U_k, P) - valve_flow(U_k, P_k))

(the requested flow, plus the plant map's change with the chamber pressure P at the held
voltage).  The reason: at rest the requested flows sit at the inverse table's node of zero flow,
and within about 1e-8 kg/s of it the bilinear tables do not invert each other (delivered /
requested flow = 8.6 at 1e-9 kg/s, 2.7 at 1e-8, 1.10 at 1e-7, 1.016 at 1e-6, 1.0008 at 1e-5,
measured at 4.9 bar); differentiated there the chain's one-sided slope makes the loop unstable
(eigenvalues of modulus up to 1.6 for the backstepping controller at the 7.2 pose) although no
finite signal stays in that band: at 1e-8 kg/s a half-stroke chamber's pressure moves by
k r T q / V = 12-24 Pa/s.  Whether the
simulated loop agrees is what :func:`birthsim.zwidth.validate` measures (docs/findings.md).

Where.  An equilibrium (x*, xi*) of the map under a constant force F0 (0: unloaded; the push
of section 7.2: loaded), found by a settling run of the compiled simulator from the scenario's
initial state, then Newton's iteration on z = Phi(z) with the Jacobian above (to rounding).  At
it the pistons are at rest, so the valve flows are the leak flows and no valve saturates (the
saturation of the inverse map is checked and refused: the linearization holds where the
anti-windup of the integrators does nothing).

What the nonsmooth parts become.  The plant's Coulomb friction of eq. (9) is F_c tanh(v / v_sgn)
(the smoothed sign the models use, parameter ``v_sgn``), and the controllers' compensation has
its own tanh(v / ctl_v_sgn): at rest both are linearized at their slope F_c / v_sgn
(7500 N s/m at the defaults): the linearization is the small-signal response for piston speeds
well below v_sgn (the pre-sliding regime of that law), not the response of a sliding piston.
The valve map is bilinear in its table (:class:`birthsim_models.valve.Lookup`): its Jacobian is
the slope of the cell the equilibrium sits in.  The valves have no spool dynamics in the ideal
loop (the spool lag is the rig sensing's, ``sensors.mode = "rig"``, not linearized here).  The
LuGre plant (``friction_lugre = 1``) is refused: at rest every bristle deflection within the
stiction band is an equilibrium (no isolated point to linearize about).  Under eq. (9) the
bristle states are not part of the model (they stay 0): they are left out of z.

CasADi is imported inside the functions that build the map (like :mod:`birthsim.symbolic`):
this module imports with CasADi blocked, and needs the symbolic extra (``make setup``) only to
linearize.  The composition uses only registry functions (no new equation), as the runtime's
CasADi path composes its period (:func:`birthsim.sim._run_casadi`); it lives here rather than
in ``models/`` or ``codegen/`` because it emits no C: there it would change the generated
library's content hash without changing a line of it.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace

import numpy as np

from birthsim_models import controller_table
from birthsim_models import layout as L
from birthsim_models import params as _params
from birthsim_models import valve_data

from . import signals
from .errors import InfeasibleScenarioError, ScenarioError

# Outputs of the linearized loop (y = C z), their units
OUTPUTS = ("x_c", "y_c", "v_x", "v_y")
OUTPUT_UNITS = ("m", "m", "m/s", "m/s")
INPUTS = ("F_ex", "F_ey")
# State scales for Newton's stopping test and the finite differences (own choice: a thousandth of a
# typical excursion of each group: 1 mm, 1 mm/s, 1 kPa, 1 K; N s for the integrators and the observer)
STATE_SCALE = {"q": 1e-3, "qdot": 1e-3, "P": 1e3, "T": 1.0, "zb": 1e-6}
XI_SCALE = 1e-3
SETTLE_S = 8.0               # s, settling run before Newton: > 10 times the slowest mode B_cl / K_cl (0.67 s, 7.2)
SETTLE_RAMP_S = 0.5          # s, raised-cosine ramp of the load F0 in the settling run (own choice: no end stop)
NEWTON_TOL = 1e-10           # Newton stops when every correction is below this times its state scale
NEWTON_MAX = 30


def kept_states(p_plant) -> list[int]:
    """Indices of the plant state kept in z: all but the bristles under eq. (9); LuGre is refused."""
    if float(p_plant[_params.INDEX["friction_lugre"]]) > 0.5:
        raise InfeasibleScenarioError(
            "friction_lugre = 1 is refused by the linearization: at rest every bristle deflection inside the "
            "stiction band is an equilibrium (no isolated point to linearize about); set params.friction_lugre = 0")
    zb = range(L.STATE.size)[L.STATE["zb"]]
    return [i for i in range(L.STATE.size) if i not in zb]


def state_names(p_plant) -> list[str]:
    """Names of z: the kept plant states, then xi."""
    return [L.STATE.names[i] for i in kept_states(p_plant)] + list(L.XI.names)


def state_scales(p_plant) -> np.ndarray:
    """A scale per element of z (units of the element; :data:`STATE_SCALE`)."""
    per = {}
    for g, s in STATE_SCALE.items():
        for i in range(L.STATE.size)[L.STATE[g]]:
            per[i] = s
    return np.r_[[per[i] for i in kept_states(p_plant)], np.full(L.XI.size, XI_SCALE)]


@dataclass
class Pose:
    """Where the loop is linearized: controller, reference, request, load and the run's data.

    ``ref`` (layout ``ref``) and ``sched`` (layout ``sched``) are held constant; ``F0`` (N) is the
    constant Cartesian force of the equilibrium.  ``p_plant``, ``p_ctl``, the two valve maps and the
    control period's grid come from the scenario (:func:`pose`).
    """
    controller: str
    ref: np.ndarray
    sched: np.ndarray
    F0: np.ndarray
    p_plant: np.ndarray
    p_ctl: np.ndarray
    map_plant: object
    map_ctl: object
    n_sub: int
    h: float
    x_init: np.ndarray
    scenario: object = None
    pos_d: np.ndarray = field(default_factory=lambda: np.zeros(2))

    @property
    def dt(self) -> float:
        return self.n_sub * self.h

    def with_request(self, K=None, B=None, K_xy=None) -> "Pose":
        """The same pose with K_clx = K_cly = ``K`` (N/m), (B_cl1, B_cl2) = ``B`` (N s/m), K_clxy = ``K_xy``."""
        s = self.sched.copy()
        if K is not None:
            s[L.SCHED["K_cart"]] = K
        if B is not None:
            s[L.SCHED["B_cl"]] = np.asarray(B, float).reshape(2)
        if K_xy is not None:
            s[L.SCHED["K_clxy"]] = K_xy
        return replace(self, sched=s)


def pose(lib, sc, controller: str, t: float = 0.0, F0=(0.0, 0.0)) -> Pose:
    """The pose of scenario ``sc`` at time ``t``: its reference (held), its schedule there, under load ``F0``."""
    controller = controller_table.lookup(controller).name
    integrator, h, n_sub = sc.plant_grid
    if integrator != "rk4":
        raise ScenarioError(f"{sc.source}: sim.integrator = {integrator!r}: the linearization follows the rk4 "
                            f"plant step (plant_step) of the compiled simulator; set sim.integrator = 'rk4'")
    if sc.sensors.mode != "ideal":
        raise ScenarioError(f"{sc.source}: sensors.mode = {sc.sensors.mode!r}: the linearization is of the loop "
                            f"with ideal sensing (the exact state); set sensors.mode = 'ideal'")
    tt = np.array([float(t)])
    p_plant, p_ctl = np.asarray(sc.p_plant(), float), np.asarray(sc.p_ctl(), float)
    kept_states(p_plant)
    vp, vc = (np.asarray(sc.valve_map(k).vector, float) for k in ("plant", "controller"))
    if vp.shape != vc.shape or not np.array_equal(vp, vc):
        raise ScenarioError(f"{sc.source}: the plant's and the controller's valve maps differ: the linearization "
                            f"takes the inverse map as the exact inverse of the plant's (one map file); set "
                            f"[valves] controller to the plant's map")
    jet = signals.cartesian_jet(sc, tt)
    jet[:, :, 1:] = 0.0                                   # held: a pose, not a motion
    jr = lib.joint_reference.batch(pos_jet=jet, p=p_ctl)
    K_p, dK_p = signals.kpneu_reference(sc, tt)
    ref = L.ref_from_jets(jr.q_d, jr.v_d, jr.a_d, jr.j_d, K_p, 0.0 * dK_p)[0]
    from . import sim
    from birthsim_models.layout import WORKSPACE_MARGIN_NAMES
    q_d = L.REF.take(ref, ("y_d1", "y_d2"))
    m = np.asarray(lib.workspace_margins(q=q_d, p=p_ctl), float).ravel()
    if not np.all(m >= 0):
        i = int(np.flatnonzero(~(m >= 0))[0])
        raise InfeasibleScenarioError(f"{sc.source}: the reference at t = {t:g} s, (x_cd, y_cd) = ({jet[0, 0, 0]:.4f}, "
                                      f"{jet[0, 1, 0]:.4f}) m, is outside the workspace: {WORKSPACE_MARGIN_NAMES[i]}")
    x0 = sim.initial_state(lib, sc, p_plant)
    x0[L.STATE["q"]] = q_d                                # the settling run starts at the reference, at rest
    return Pose(controller, ref, signals.schedule(sc, tt)[0], np.asarray(F0, float).reshape(2), p_plant, p_ctl,
                sc.valve_map("plant"), sc.valve_map("controller"), int(n_sub), float(h), x0, sc,
                np.asarray(jet[0, :, 0], float))


_MAPS: dict = {}          # packed valve maps by digest, for the cache of _period


@functools.lru_cache(maxsize=8)
def _period(controller: str, n_sub: int, kept: tuple, plant_digest: str, ctl_digest: str):
    """CasADi (z, F, ref, sched, h, p_plant, p_ctl) -> (z_next, y, A, B, C, U, q_req, q_sat) of the module docstring."""
    import casadi as ca

    from . import symbolic

    vp, vc = _MAPS[plant_digest], _MAPS[ctl_digest]
    step = symbolic.for_map("plant_step_flows", vp)
    flow = symbolic.for_map("valve_flow", vp)
    ctl = symbolic.for_map(controller, vc)
    fkm, jac = symbolic.for_map("fkm", vc), symbolic.for_map("jacobian", vc)
    nz = len(kept) + L.XI.size
    z, F = ca.MX.sym("z", nz), ca.MX.sym("F", L.FORCE.size)
    ref, sched = ca.MX.sym("ref", L.REF.size), ca.MX.sym("sched", L.SCHED.size)
    h = ca.MX.sym("h")
    pp, pc = ca.MX.sym("p_plant", _params.N_PARAMS), ca.MX.sym("p_ctl", _params.N_PARAMS)
    parts = [ca.MX(0.0)] * L.STATE.size
    for j, i in enumerate(kept):
        parts[i] = z[j]
    x = ca.vertcat(*parts)
    xi = z[len(kept):]
    meas = x[L.STATE[L.MEAS.names]]
    out = ctl(meas=meas, ref=ref, sched=sched, xi=xi, p=pc)
    U, P_k = out["U"], x[L.STATE["P"]]
    q_k = flow(U=U, P=P_k, p=pp)["q_m"]
    gain = pp[_params.INDEX["valve_gain"]]
    xx = x
    for _ in range(n_sub):
        # the valve chain, inverse map then the plant's map, as an exact inverse (module docstring): the flows
        # requested, times the plant's valve_gain, plus the plant map's change with the pressure at the held voltage
        q_m = gain * out["q_sat"] + flow(U=U, P=xx[L.STATE["P"]], p=pp)["q_m"] - q_k
        xx = step(x=xx, q_m=q_m, F_cart=F, h=h, p=pp)["x_next"]
    xi_next = xi + (n_sub * h) * out["xi_dot"]
    z_next = ca.vertcat(xx[list(kept)], xi_next)
    q, qdot = x[L.STATE["q"]], x[L.STATE["qdot"]]
    y = ca.vertcat(fkm(q=q, p=pp)["pos"], ca.mtimes(jac(q=q, p=pp)["J"], qdot))
    return ca.Function("closed_loop_period", [z, F, ref, sched, h, pp, pc],
                       [z_next, y, ca.jacobian(z_next, z), ca.jacobian(z_next, F), ca.jacobian(y, z),
                        out["U"], out["q_req"], out["q_sat"]],
                       ["z", "F", "ref", "sched", "h", "p_plant", "p_ctl"],
                       ["z_next", "y", "A", "B", "C", "U", "q_req", "q_sat"])


def period_function(ps: Pose):
    """The CasADi function of one closed-loop period at ``ps`` (cached per controller and maps)."""
    keys = []
    for m in (ps.map_plant, ps.map_ctl):
        v = np.ascontiguousarray(m.vector, float)
        d = valve_data.digest(v)
        _MAPS.setdefault(d, v.copy())
        keys.append(d)
    return _period(ps.controller, ps.n_sub, tuple(kept_states(ps.p_plant)), *keys)


def evaluate(ps: Pose, z, F=None) -> dict:
    """The period function at z (and the force F, default F0), as numpy arrays by output name."""
    f = period_function(ps)
    F = ps.F0 if F is None else np.asarray(F, float)
    res = f(z=z, F=F, ref=ps.ref, sched=ps.sched, h=ps.h, p_plant=ps.p_plant, p_ctl=ps.p_ctl)
    return {k: np.array(v, float).squeeze(axis=-1) if np.array(v).shape[-1] == 1 else np.array(v, float)
            for k, v in res.items()}


def z_of(ps: Pose, x, xi) -> np.ndarray:
    """z from a plant state ``x`` and controller state ``xi``."""
    return np.r_[np.asarray(x, float)[kept_states(ps.p_plant)], np.asarray(xi, float)]


def x_xi_of(ps: Pose, z):
    """(x, xi) from z (the bristles 0)."""
    kept = kept_states(ps.p_plant)
    x = np.zeros(L.STATE.size)
    x[kept] = z[:len(kept)]
    return x, np.asarray(z[len(kept):], float).copy()


def settle(lib, ps: Pose, seconds: float = SETTLE_S):
    """(x, xi) after a compiled run of ``seconds`` at the pose, from the scenario's initial state, F0 ramped in."""
    n = int(round(seconds / ps.dt))
    t = np.arange(n) * ps.dt
    ramp = np.where(t < SETTLE_RAMP_S, 0.5 - 0.5 * np.cos(np.pi * np.minimum(t, SETTLE_RAMP_S) / SETTLE_RAMP_S), 1.0)
    fext = np.ascontiguousarray(ramp[:, None] * ps.F0[None, :])
    x, xi = np.ascontiguousarray(ps.x_init.copy()), np.zeros(L.XI.size)
    log = run(lib, ps, x, xi, fext)
    return x, xi, log


def run(lib, ps: Pose, x, xi, fext):
    """The compiled simulator over ``len(fext)`` periods at the pose from (x, xi) (updated in place); the log."""
    n = fext.shape[0]
    log = np.zeros((n, len(lib.manifest["log_columns"])))
    ref = np.ascontiguousarray(np.tile(ps.ref, (n, 1)))
    sched = np.ascontiguousarray(np.tile(ps.sched, (n, 1)))
    status, done = lib.driver.simulate(ps.controller, ps.n_sub, ps.h, ps.p_plant, ps.p_ctl, x, xi, ref, sched,
                                       np.ascontiguousarray(fext, float), log, map_plant=ps.map_plant.vector,
                                       map_ctl=ps.map_ctl.vector)
    if status:
        from .errors import DivergenceError
        raise DivergenceError(f"{ps.controller}: the run at the pose stopped after {done} of {n} periods: "
                              f"{lib.driver.STATUS.get(status, status)}", t=done * ps.dt, state=x.copy())
    return log


@dataclass
class Linearization:
    """The loop linearized at an equilibrium: z_k+1 = A z_k + B F_k, y_k = C z_k (deviations)."""
    pose: Pose
    z: np.ndarray                 # the equilibrium (x*, xi*), the kept states
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    names: list
    y: np.ndarray                 # the outputs at the equilibrium (position, velocity)
    U: np.ndarray                 # the voltages there
    residual: float               # max |Phi(z) - z| / scale at the equilibrium
    newton_steps: int

    @property
    def dt(self) -> float:
        return self.pose.dt

    @property
    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(self.poles)))

    @property
    def stable(self) -> bool:
        return self.spectral_radius < 1.0

    def ss(self, velocity: bool = True):
        """A ``control.StateSpace`` (dt = the control period): inputs F_ex, F_ey (N), outputs x_c, y_c (m) and,
        with ``velocity``, v_x, v_y (m/s); states the deviations of z (:func:`state_names`)."""
        import control
        rows = 4 if velocity else 2
        return control.ss(self.A, self.B, self.C[:rows], np.zeros((rows, 2)), self.dt,
                          inputs=list(INPUTS), outputs=list(OUTPUTS[:rows]), states=list(self.names),
                          name=f"{self.pose.controller}_closed_loop")

    def compliance(self, f_hz) -> np.ndarray:
        """H(e^{j w T}) = X / F (m/N), (n, 2, 2): position out, force in, at the frequencies ``f_hz``."""
        return compliance(self.A, self.B, self.C[:2], self.dt, f_hz)

    def dc_compliance(self) -> np.ndarray:
        """X / F at DC (m/N): C (I - A)^-1 B on the position outputs."""
        return self.C[:2] @ np.linalg.solve(np.eye(self.A.shape[0]) - self.A, self.B)


def compliance(A, B, C, dt, f_hz) -> np.ndarray:
    """C (zI - A)^-1 B at z = e^{j 2 pi f dt} for each frequency of ``f_hz`` (Hz): (n, outputs, inputs)."""
    zz = np.exp(2j * np.pi * np.asarray(f_hz, float).reshape(-1) * dt)
    eye = np.eye(A.shape[0])
    return np.stack([C @ np.linalg.solve(zk * eye - A, B) for zk in zz])


def equilibrium(lib, ps: Pose, z0=None):
    """(z*, Newton steps, residual): the fixed point of the period map at ``ps``, from z0 or a settling run."""
    moving = ""
    if z0 is None:
        x, xi, _ = settle(lib, ps)
        z = z_of(ps, x, xi)
        v = float(np.max(np.abs(x[L.STATE["qdot"]])))
        moving = f" (the settling run of {SETTLE_S:g} s ends with a piston at {v:.3g} m/s"
        moving += ": a limit cycle or an unstable loop)" if v > 1e-6 else ")"
    else:
        z = np.asarray(z0, float).copy()
    s = state_scales(ps.p_plant)
    eye = np.eye(z.size)
    for k in range(NEWTON_MAX):
        e = evaluate(ps, z)
        try:
            dz = np.linalg.solve(e["A"] - eye, -(e["z_next"] - z))
        except np.linalg.LinAlgError:
            break
        z = z + dz
        if not np.all(np.isfinite(z)):
            break
        if np.max(np.abs(dz) / s) < NEWTON_TOL:
            e = evaluate(ps, z)
            return z, k + 1, float(np.max(np.abs(e["z_next"] - z) / s))
    raise InfeasibleScenarioError(f"{ps.controller}: no equilibrium found at the pose: Newton's iteration on the "
                                  f"period map did not converge in {NEWTON_MAX} steps{moving}")


def linearize(lib, ps: Pose, z0=None) -> Linearization:
    """The loop linearized at the equilibrium of ``ps`` (module docstring); refuses a saturated valve there."""
    z, steps, resid = equilibrium(lib, ps, z0)
    e = evaluate(ps, z)
    sat = np.abs(e["q_sat"] - e["q_req"]) > 1e-9 * np.maximum(np.abs(e["q_req"]), 1e-9)
    if np.any(sat):
        i = int(np.flatnonzero(sat)[0])
        raise InfeasibleScenarioError(
            f"{ps.controller}: at the equilibrium valve {L.QREQ.names[i]} saturates (requested {e['q_req'][i]:.4g} "
            f"kg/s, delivered {e['q_sat'][i]:.4g} kg/s): the linearization holds where no valve saturates")
    return Linearization(ps, z, e["A"], e["B"], e["C"], state_names(ps.p_plant), e["y"], e["U"], resid, steps)


# --- the request the loop is asked to render ------------------------------------------------------

def cartesian_request(lib, ps: Pose, q=None):
    """(M_cart, B_cart, K_cart) (2x2 each, kg, N s/m, N/m): the impedance requested at the pose.

    K_cart = [[K_clx, K_clxy], [K_clxy, K_cly]] (the schedule), B_cart = J^-T diag(B_cl1, B_cl2) J^-1
    (the joint dampings of eq. 62 at the end effector, as models/backstepping_full.py renders them),
    M_cart = J^-T M(q) J^-1: the plant's own apparent mass at the end effector (eq. 5's M(q) carried
    by eq. 65's J): no controller of the table shapes the mass, so this is the mass a hand feels.
    ``q`` defaults to the reference's joint position.
    """
    q = L.REF.take(ps.ref, ("y_d1", "y_d2")) if q is None else np.asarray(q, float)
    J = np.asarray(lib.jacobian(q=q, p=ps.p_plant), float).reshape(2, 2)
    Mq = np.asarray(lib.mass_matrix(q=q, p=ps.p_plant), float).reshape(2, 2)
    Ji = np.linalg.inv(J)
    s = ps.sched
    K = np.array([[s[L.SCHED["K_clx"]], s[L.SCHED["K_clxy"]]], [s[L.SCHED["K_clxy"]], s[L.SCHED["K_cly"]]]])
    B = Ji.T @ np.diag(s[L.SCHED["B_cl"]]) @ Ji
    M = Ji.T @ Mq @ Ji
    return 0.5 * (M + M.T), 0.5 * (B + B.T), K
