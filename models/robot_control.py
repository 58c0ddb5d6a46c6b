"""The full-model backstepping controller built from a robot file: n cylinders driving an n-dimensional task space.

Issue 24, section 2 (the last group): :mod:`backstepping_full`'s law -- position errors in the task space, a
virtual pneumatic force, a force loop with an integrator, a pneumatic stiffness loop, each step solving the
control model for the control that gives a chosen closed loop -- written for any robot of a file, on the file's
control model (:class:`birthsim_models.robot_plant.ControlModel`: the file's full mechanics M_y, C_y, G_y in the
piston positions y, the polytropic chambers (13) with dead volumes, the A-T transform (14), eqs. (15), (16)).
Input: a validated :class:`birthsim_models.robot.Robot`; output: CasADi SX.  Pure: no I/O.  Not in the paper:
the paper's design (section 5) is BirthSIM's; everything below is the project's own derivation, the
generalization of :mod:`backstepping_full` (whose docstring says what is proven and what is not: the same holds
here).

Notation: y (n) the piston positions (the control model's coordinates, file order of the cylinders), v = ydot;
p = task(y) (n) the task coordinates of ``[task]`` (m; rad for an orientation), J = dp/dy the task Jacobian;
M_y(y) the mass matrix of the bodies in y; F, K (n) the pneumatic forces and stiffnesses F_pneu_c, K_pneu_c.

1. ``e = task(y) - p_d`` and ``de = J v - pdot_d`` with ``p_d = task(y_d)``, ``pdot_d = J(y_d) v_d`` from the
   piston reference jet (y_d, v_d, a_d, j_d per cylinder, as eq. 22), so that d e / dt = de exactly.
2. **Virtual force** F* (N, one per cylinder) solves the model's task acceleration ``pddot = d/dt (J v)`` along
   the control model (affine in F: checked; ``G_F = d pddot / dF = J M_y^-1``) for the wanted closed loop

       M_t (pddot - pddot_d) = -K e - B de - 1/2 (dM_t/dt) de,     M_t = J^-T M_y J^-1          (a)

   M_t the task-space inertia (``M_t^-1 = G_F J^T``, regular where J is), K and B the requested stiffness and
   damping, any symmetric positive-definite n x n matrices (inputs; :func:`check_request` refuses others).
   The last term is this generalization's own: ``1/2 de^T (dM_t/dt) de`` is the kinetic term's share of dV/dt
   that a configuration-dependent M_t adds, and (a) takes it out, so that (b) below holds for any robot; it is
   quadratic in the velocity error (0 at rest, so the deflection law is untouched) and 0 for BirthSIM, whose
   M_t = M I is constant (the point mass: M_y = M J^T J), where (a) is :mod:`backstepping_full`'s (a).
   **Deflection law**: at rest under a task force F_e the plant's acceleration gains ``M_t^-1 F_e`` (the model
   without F_e is the plant with it, minus ``J M_y^-1 J^T F_e``), so with F = F* the rest satisfies
   ``K e = F_e``: the deflection is ``K^-1 F_e`` on the full nonlinear kinematics, at any regular pose.
3. **Force loop**: ``z_F = F - F*``, ``xi = int z_F dt`` (n, file order); q_mA_c solves, cylinder by cylinder
   (each dF_c/dt is affine in its own q_mA_c, eq. 16),

       dz_F/dt = -C_F z_F - K_iF xi - (M_t G_F)^T de                                           (c)

   (``M_t G_F = J^-T``: the term that cancels the coupling ``M_t G_F z_F`` of z_F into (a)); C_F, K_iF diagonal,
   the parameters ``C_F_<cyl>`` (1/s) and ``K_iF_<cyl>`` (1/s^2).  dF*/dt is CasADi's chain rule of F* along the
   control model and the reference rates (:func:`ref_rate`), the Coulomb direction ``sgn`` held constant (an
   input, as the paper's b_2 = F_v2), K and B held constant (or differentiated through the reference when they
   are expressions of it, as BirthSIM's B_cart), the model carrying the external task force F_hat (an input: the
   observer's estimate, :mod:`observer`; F* itself does not depend on it, for the reason of
   :func:`backstepping_full.derive`, which holds with M_t in place of M).
4. **Stiffness loop**: q_mT_c solves ``dz_K/dt = -C_K z_K``, ``z_K = K - K_pneud`` (C_K = diag(``C_K_<cyl>``),
   1/s), after q_mA_c is known (dK/dt is affine in (q_mA, q_mT), eq. 16).

Lyapunov function (:func:`lyapunov`)::

    V = 1/2 de^T M_t de + 1/2 e^T K e + 1/2 z_F^T z_F + 1/2 xi^T K_iF xi + 1/2 z_K^T z_K

and along the nominal closed loop -- the control model closed by (a), (c) and step 4, applied continuously,
K constant and symmetric, the Coulomb direction held, dxi/dt = z_F -- with F = F* + z_F in (a)
(``M_t (pddot - pddot_d) = -K e - B de - 1/2 dM_t/dt de + M_t G_F z_F + F_hat``):

    dV/dt = de^T M_t d(de)/dt + 1/2 de^T (dM_t/dt) de + e^T K de + z_F^T dz_F/dt + xi^T K_iF z_F + z_K^T dz_K/dt
          = -de^T B de - z_F^T C_F z_F - z_K^T C_K z_K (+ de^T F_hat)                         (b)

negative semi-definite for B positive definite (F_hat = 0: the model of section 4).  That is what is proven
(:func:`lyapunov_rate` is the chain rule of V along that loop; tests/test_robot_control.py compares it with (b)
for three robots), and all that is: as for :mod:`backstepping_full`, a constant reference gives convergence by
LaSalle's invariance principle, a moving one does not, and nothing here is a statement about the plant with its
sampled controls and re-evaluated sgn.  V adds an energy (J) to squared forces (N^2), as today's: a Lyapunov
function, not an energy.

Reference (layout :attr:`Law.ref`, names from the file): ``y_d_<c>, v_d_<c>, a_d_<c>, j_d_<c>`` the piston
reference jet, ``K_pneud_<c>, dK_pneud_<c>`` the pneumatic stiffness references and their rates.  The rates of
j_d and dK_pneud are not supplied: the derivation checks that F* depends on neither.

Refusals (:class:`ControlRequestError`, one line naming the file, the value and the bound): a number of
cylinders different from the task dimension (:func:`build`); K or B not symmetric positive definite, or a task
Jacobian at the requested reference whose condition number exceeds :data:`COND_MAX` (:func:`check_request`).

BirthSIM: with ``robots/birthsim.toml``, K = K_cart of the schedule and B = B_cart = J(q_d)^-T diag(B_cl) J(q_d)^-1
(an expression of the reference), the gains of :data:`BIRTHSIM_GAINS`, this law equals
:func:`backstepping_full.derive` (u, z_F, z_K, F*, dF*/dt) to 1e-12 (tests/test_robot_control.py, with the
orders of today's layouts: cm_input (q_mA2, q_mT2, q_mA1, q_mT1), xi (int z_F2, int z_F1), ref by cylinder).
Today's derive is written on BirthSIM's layouts and ParamView, so it is not reused as is; this module is its
n-cylinder form, and the test is what ties the two.

Checks (tests/test_robot_control.py; ``python tests/test_robot_control.py`` prints the numbers): BirthSIM's
u, z_F, z_K, F*, dF*/dt, e, de equal backstepping_full.derive at 300 seeded states and references to 1.7e-15 of
each element's range; dV/dt along the nominal loop equals (b) to 7.2e-15 of the terms that cancel in it (BirthSIM
1.1e-15, the 1-DOF bench 1.2e-15, the arm 7.2e-15; 200 states, random SPD K and B); the nominal loop with a
constant task force comes to rest with K e = F to 3.2e-7 (the arm: 3 poses x 3 forces, a full K; 7.3e-6 without
F_hat in the model) and the bench's static stiffness F / e equals the request to 9e-14 at five positions across
its stroke; dF*/dt, pddot and dV/dt agree with central differences in time to 1.5e-7.  Found: at the arm's
mid-stroke pose theta2 = -0.14 rad (cond(J) = 99), and a 5 N pull along x carries it through the singular
theta2 = 0 before it comes to rest: a request that passes :func:`check_request` at its reference may still
cross a singularity on its way to the deflected rest (a path of references, one per row, is checked point by
point).  Found too: with the Coulomb direction re-evaluated along the run (tanh(v / 2 mm/s), in the model as
the plant and in the law alike) instead of held, the same loop does not come to rest: after 10 s the bench is
still moving (|v| = 2.2e-4 m/s) with |K e - F| / |F| = 0.109 at every position, and BirthSIM (this law is
today's there) with 0.059 and |v| = 0.07 m/s (``python tests/test_robot_control.py``, the Coulomb line): the
held sgn leaves out of dF*/dt the term F_c / v_sgn (5e3 N s/m) times the acceleration near v = 0, a fast
friction feedback the force loop (C_F = 150 1/s) cannot follow.  The rest of (b) is the held-sgn loop's.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import robot as R
from . import robot_plant as RP
from .backstepping import affine
from .params import BY_NAME as _TODAY, Param

__all__ = ["BIRTHSIM_GAINS", "COND_MAX", "ControlRequestError", "Law", "build", "check_request", "control_params",
           "derive", "functions", "lyapunov", "lyapunov_rate", "lyapunov_rate_claimed", "params", "ref_rate"]

# The largest condition number of the task Jacobian J(y_d) (task coordinates in m and rad, pistons in m) at the
# requested reference  [own].  Why: F* = M_y J^-1 (...) asks, per unit of task acceleration, up to cond(J) times
# more piston acceleration along the worst direction than along the best, and the stiffness K e along that
# direction needs J^-1 of it; beyond three decades a task error that is rounding along the best direction
# saturates a cylinder (its flow or stroke) along the worst, and the requested stiffness cannot be rendered.
# Measured (tests/test_robot_control.py): BirthSIM 1.08-7.9 over its strokes, the arm 18-6.5e3 (singular at
# theta2 = 0, inside its strokes; 99 at mid-stroke), the 1-DOF bench 1.
COND_MAX = 1e3
SYM_RTOL = 1e-12        # |K - K^T| above this times max |K| is not symmetric (rounding of a symmetric input)  [own]

# BirthSIM's gains in today's names (models/params.py): cylinder 1's force and stiffness loops are the paper's
# z7, z8 (C7, C8), cylinder 2's z3, z4 (C3, C4); the integrators K_iF = ctl_full_Ki (backstepping_full step 3)
BIRTHSIM_GAINS = {"C_F_1": "C7", "C_F_2": "C3", "C_K_1": "C8", "C_K_2": "C4", "K_iF_1": "ctl_full_Ki",
                  "K_iF_2": "ctl_full_Ki"}
_GAIN_DEFAULTS = (("C_F", "C3", "force-loop gain of the cylinder (step 3, (c))"),
                  ("C_K", "C4", "pneumatic stiffness loop gain of the cylinder (step 4)"),
                  ("K_iF", "ctl_full_Ki", "force-loop integral gain of the cylinder (step 3, (c))"))


class ControlRequestError(ValueError):
    """A request the law cannot serve (one line naming the file, the value and the bound)."""


def control_params(r: R.Robot) -> tuple[Param, ...]:
    """The law's gains per cylinder, ``C_F_<c>``, ``C_K_<c>``, ``K_iF_<c>``: today's defaults and bounds (C3, C4,
    ctl_full_Ki of models/params.py; BirthSIM's cylinders as :data:`BIRTHSIM_GAINS`, whose defaults are equal)."""
    out = []
    for c in r.cylinders:
        for name, today, doc in _GAIN_DEFAULTS:
            t = _TODAY[BIRTHSIM_GAINS.get(f"{name}_{c}", today)]
            out.append(Param(f"{name}_{c}", t.unit, t.default, t.lo, t.hi, f"{doc} {c}",
                             f"models/params.py {t.name} ({t.source})"))
    return tuple(out)


def params(r: R.Robot) -> tuple[Param, ...]:
    """The parameter table of the law: the plant's (:func:`robot_plant.plant_params`) and the gains."""
    return RP.plant_params(r) + control_params(r)


@dataclass
class Law:
    """The law of one robot (:func:`build`): its plant, its control model, parameter table, reference layout."""
    robot: R.Robot
    plant: RP.RobotPlant
    model: RP.ControlModel
    table: tuple
    ref: RP.Names
    task: ca.Function                   # y -> task coordinates (n)

    @property
    def n(self) -> int:
        return self.plant.n

    @property
    def cylinders(self) -> list:
        return self.plant.cylinders

    def params(self, p=None) -> RP.Values:
        return RP.Values(self.table, p)


def build(r: R.Robot, dead: bool = True) -> Law:
    """The law of a robot; ControlRequestError when its number of cylinders is not its task dimension.
    ``dead``: the control model's chambers with the dead volumes (today's) or without (eq. 13)."""
    n, coords = len(r.cylinders), list(r.task["coordinates"])
    if n != len(coords):
        raise ControlRequestError(f"{r.file}: {n} cylinders for {len(coords)} task coordinates ({', '.join(coords)}):"
                                  " the full-model law renders an n x n task stiffness with n cylinders, so it needs "
                                  "as many cylinders as task coordinates")
    pl = RP.build(r)
    cyl = pl.cylinders
    ref = RP.Names([(g, [f"{g}_{c}" for c in cyl]) for g in ("y_d", "v_d", "a_d", "j_d", "K_pneud", "dK_pneud")])
    task = ca.Function("task", [pl.kin.s], [pl.kin.task()], ["y"], ["p"])
    return Law(r, pl, RP.ControlModel(pl, dead=dead), params(r), ref, task)


_RATE_OF = {"y_d": "v_d", "v_d": "a_d", "a_d": "j_d", "K_pneud": "dK_pneud"}
NOT_DIFFERENTIATED = ("j_d", "dK_pneud")


def ref_rate(law: Law, ref):
    """d(ref)/dt as far as the law needs it (eq. 22's jet): the rates of j_d and dK_pneud are 0 (not supplied)."""
    parts = []
    for g in law.ref.groups:
        parts.append(ref[law.ref[_RATE_OF[g]]] if g in _RATE_OF else ca.SX.zeros(law.n))
    return ca.vertcat(*parts)


def _gains(law: Law, P: RP.Values):
    g = lambda k: ca.vertcat(*[P[f"{k}_{c}"] for c in law.cylinders])  # noqa: E731
    return g("C_F"), g("K_iF"), g("C_K")


def derive(law: Law, X, U, ref, K, B, xi, sgn, P: RP.Values, F_hat=None) -> dict:
    """The law as expressions of the symbols X (the control model's state), U (its input), ref (:attr:`Law.ref`),
    K, B (n x n, held constant in the derivatives but through ``ref``), xi (n, int z_F dt, file order), sgn (n,
    the Coulomb direction, held) and F_hat (n, the task force the model is given; None: none).  Returns e, de, F*,
    dF*/dt, z_F, z_K, the controls ``u`` (the model's input order q_mA_1, q_mT_1, ...), the model's Xdot, M_t, G_F
    and the pieces of V (module docstring, steps 1-4)."""
    cm, pl, n = law.model, law.plant, law.n
    Xs = cm.state
    Xdot0 = cm.rhs(X, U, P, sgn)
    Xdot = Xdot0 if F_hat is None else cm.rhs(X, U, P, sgn, F_hat)
    refdot = ref_rate(law, ref)
    dt0 = lambda ex: ca.jtimes(ex, X, Xdot0) + ca.jtimes(ex, ref, refdot)   # noqa: E731
    dt = lambda ex: ca.jtimes(ex, X, Xdot) + ca.jtimes(ex, ref, refdot)     # noqa: E731
    y, v, F, Kp = (X[Xs[g]] for g in ("q", "qdot", "F", "K"))
    y_d, v_d = ref[law.ref["y_d"]], ref[law.ref["v_d"]]
    M_y, _, _, J, _ = pl.mech(y, v)
    J_d = pl.mech(y_d, v_d)[3]
    p_d, pdot_d = law.task(y_d), J_d @ v_d
    pddot_d = ca.jtimes(pdot_d, ref, refdot)
    e, de = law.task(y) - p_d, J @ v - pdot_d
    # step 2: pddot is affine in F; M_t^-1 = G_F J^T; solve (a) for F*
    pddot = dt0(J @ v)
    G_F = ca.jacobian(pddot, F)
    if ca.depends_on(G_F, F):
        raise AssertionError("pddot is not affine in F_pneu")
    a0 = ca.substitute(pddot, F, ca.SX.zeros(n))
    Mt_inv = G_F @ J.T
    Mt = ca.inv(Mt_inv)
    dMt_inv = ca.reshape(dt0(ca.vec(Mt_inv)), n, n)                # d(M_t^-1)/dt (depends on y, v only)
    # M_t^-1 (1/2 dM_t/dt de) = -1/2 d(M_t^-1)/dt M_t de
    target = pddot_d - Mt_inv @ (K @ e + B @ de) + 0.5 * dMt_inv @ (Mt @ de)
    F_star = ca.solve(G_F, target - a0)
    fixed = ca.vertcat(*[ref[law.ref[g]] for g in NOT_DIFFERENTIATED])
    if ca.depends_on(F_star, fixed):
        raise AssertionError("F* depends on a reference whose rate is not supplied")
    dF_star = dt(F_star)
    if ca.depends_on(dF_star, U):
        raise AssertionError("dF*/dt depends on the controls: the model is not in strict-feedback form")
    # step 3: the force loop, one q_mA per cylinder
    C_F, Ki_F, C_K = _gains(law, P)
    z_F = F - F_star
    cross = (Mt @ G_F).T @ de
    dzF_want = -C_F * z_F - Ki_F * xi - cross
    Fdot = Xdot[Xs["F"]]
    q_A = []
    for i in range(n):
        a, b = affine(Fdot[i], U[2 * i])
        q_A.append((dF_star[i] + dzF_want[i] - a) / b)
    # step 4: the stiffness loop, q_mT after q_mA
    K_d, dK_d = ref[law.ref["K_pneud"]], ref[law.ref["dK_pneud"]]
    z_K = Kp - K_d
    Kdot = Xdot[Xs["K"]]
    u = []
    for i in range(n):
        a, b = affine(ca.substitute(Kdot[i], U[2 * i], q_A[i]), U[2 * i + 1])
        u += [q_A[i], (dK_d[i] - C_K[i] * z_K[i] - a) / b]
    u = ca.vertcat(*u)
    if ca.depends_on(u, U):
        raise AssertionError("a real control depends on a control not yet designed")
    return dict(e=e, de=de, F_star=F_star, dF_star=dF_star, z_F=z_F, z_K=z_K, xi=xi, u=u, Xdot=Xdot, K=K, B=B,
                C_F=C_F, Ki_F=Ki_F, C_K=C_K, G_F=G_F, M_t=Mt, J=J, pddot=pddot,
                F_hat=ca.SX.zeros(n) if F_hat is None else F_hat)


def lyapunov_terms(d: dict) -> dict:
    """The five terms of V (module docstring), by name."""
    e, de, z_F, z_K, xi = d["e"], d["de"], d["z_F"], d["z_K"], d["xi"]
    return {"kinetic": 0.5 * ca.dot(de, d["M_t"] @ de), "spring": 0.5 * ca.dot(e, d["K"] @ e),
            "force": 0.5 * ca.dot(z_F, z_F), "integral": 0.5 * ca.dot(xi, d["Ki_F"] * xi),
            "stiffness": 0.5 * ca.dot(z_K, z_K)}


def lyapunov(d: dict):
    """V = 1/2 de^T M_t de + 1/2 e^T K e + 1/2 z_F^T z_F + 1/2 xi^T K_iF xi + 1/2 z_K^T z_K."""
    return sum(lyapunov_terms(d).values(), ca.SX(0))


def lyapunov_rate_claimed(d: dict):
    """(b): -de^T B de - z_F^T C_F z_F - z_K^T C_K z_K + de^T F_hat."""
    de, z_F, z_K = d["de"], d["z_F"], d["z_K"]
    return (-ca.dot(de, d["B"] @ de) - ca.dot(z_F, d["C_F"] * z_F) - ca.dot(z_K, d["C_K"] * z_K)
            + ca.dot(de, d["F_hat"]))


def lyapunov_rate(law: Law, d: dict, X, ref, xi, U, terms: bool = False):
    """dV/dt along the nominal closed loop: the chain rule of V with U = u (the laws), dxi/dt = z_F and the
    reference rates (K held).  ``terms``: the chain rule of each term of V (:func:`lyapunov_terms`) apart, a dict
    (their sum is dV/dt; their sizes are the scale of its rounding)."""
    Xdot_cl = ca.substitute(d["Xdot"], U, d["u"])
    refdot = ref_rate(law, ref)
    rate = lambda V: ca.jtimes(V, X, Xdot_cl) + ca.jtimes(V, ref, refdot) + ca.jtimes(V, xi, d["z_F"])  # noqa
    if terms:
        return {k: rate(V) for k, V in lyapunov_terms(d).items()}
    return rate(lyapunov(d))


# ----------------------------------------------------------------------------- the request
def _spd(r: R.Robot, name: str, A, n: int) -> np.ndarray:
    A = np.asarray(A, float)
    if A.shape != (n, n):
        raise ControlRequestError(f"{r.file}: {name} must be {n}x{n} (the task dimension), got {A.shape}")
    if not np.all(np.isfinite(A)):
        raise ControlRequestError(f"{r.file}: {name} has a non-finite entry")
    asym = float(np.abs(A - A.T).max())
    if asym > SYM_RTOL * max(float(np.abs(A).max()), 1e-300):
        raise ControlRequestError(f"{r.file}: {name} is not symmetric: max |{name} - {name}^T| = {asym:.3g} > "
                                  f"{SYM_RTOL:g} x max |{name}|")
    lam = float(np.linalg.eigvalsh(0.5 * (A + A.T)).min())
    if lam <= 0:
        raise ControlRequestError(f"{r.file}: {name} is not positive definite: its smallest eigenvalue {lam:.6g} "
                                  "<= 0")
    return A


def _cond(law: Law, y) -> tuple[float, float]:
    """(condition number, smallest singular value) of the task Jacobian at the pistons ``y``."""
    J = np.array(law.plant.mech(y, np.zeros(law.n))[3], float)
    s = np.linalg.svd(J, compute_uv=False)
    return (float(s[0] / s[-1]) if s[-1] > 0 else float("inf")), float(s[-1])


def _pistons(law: Law, y_d) -> np.ndarray:
    y_d = np.asarray(y_d, float)
    if y_d.ndim != 2 or y_d.shape[1] != law.n or not np.all(np.isfinite(y_d)):
        raise ControlRequestError(f"{law.robot.file}: the reference pistons must be rows of {law.n} finite numbers, "
                                  f"got shape {y_d.shape}")
    return y_d


def check_request(law: Law, y_d, K, B) -> float:
    """Refuse (ControlRequestError, one line) K or B not symmetric positive definite (n x n, finite), and a task
    Jacobian at the reference pistons ``y_d`` (n; or a path, one reference per row) whose condition number
    exceeds :data:`COND_MAX`; return the largest condition number met."""
    r, n = law.robot, law.n
    _spd(r, "K", K, n)
    _spd(r, "B", B, n)
    path = np.asarray(y_d, float)
    Y = _pistons(law, path.reshape(1, -1) if path.ndim == 1 else path)
    worst = 0.0
    for k, y in enumerate(Y):
        cond, smin = _cond(law, y)
        if not cond <= COND_MAX:
            at = ", ".join(f"y_{c} = {v:.6g} m" for c, v in zip(law.cylinders, y, strict=True))
            where = "" if path.ndim == 1 else f" (point {k} of {len(Y)} of the path)"
            raise ControlRequestError(f"{r.file}: the task Jacobian is singular at the reference{where} ({at}): "
                                      f"condition number {cond:.3g} > {COND_MAX:g} (robot_control.COND_MAX; "
                                      f"smallest singular value {smin:.3g})")
        worst = max(worst, cond)
    return worst


# ----------------------------------------------------------------------------- functions
def functions(law: Law) -> dict:
    """The law as CasADi Functions (SX), the parameter vector ``p`` in :attr:`Law.table`'s order:

    - ``law`` (X, ref, K, B, xi, sgn, F_hat, p) -> (u, z_F, z_K, F_star, dF_star, e, de, xi_dot);
    - ``closed_loop`` (X, xi, ref, K, B, F_task, F_hat, sgn, p) -> (Xdot, xi_dot): the nominal closed loop, the
      control model as the plant (the plant under its assumptions, tests/test_robot_plant.py) with the task
      force F_task on it, closed by the law, the Coulomb direction ``sgn`` held in both (as in (b));
    - ``lyapunov`` (X, ref, K, B, xi, sgn, F_hat, p) -> (V, dV, dV_claimed, dV_scale): V, its rate along the
      nominal loop (:func:`lyapunov_rate`), (b), and the sum of the absolute rates of V's terms (the size of
      what cancels in dV/dt)."""
    n, cm = law.n, law.model
    X, U = ca.SX.sym("X", cm.state.size), ca.SX.sym("U", cm.input.size)
    ref, xi, sgn = ca.SX.sym("ref", law.ref.size), ca.SX.sym("xi", n), ca.SX.sym("sgn", n)
    K, B = ca.SX.sym("K", n, n), ca.SX.sym("B", n, n)
    F_hat, F_task, p = ca.SX.sym("F_hat", n), ca.SX.sym("F_task", n), ca.SX.sym("p", len(law.table))
    P = law.params(p)
    d = derive(law, X, U, ref, K, B, xi, sgn, P, F_hat)
    out = {"law": ca.Function("law", [X, ref, K, B, xi, sgn, F_hat, p],
                              [d["u"], d["z_F"], d["z_K"], d["F_star"], d["dF_star"], d["e"], d["de"], d["z_F"]],
                              ["X", "ref", "K", "B", "xi", "sgn", "F_hat", "p"],
                              ["u", "z_F", "z_K", "F_star", "dF_star", "e", "de", "xi_dot"])}
    Xdot = cm.rhs(X, d["u"], P, sgn, F_task)
    out["closed_loop"] = ca.Function("closed_loop", [X, xi, ref, K, B, F_task, F_hat, sgn, p], [Xdot, d["z_F"]],
                                     ["X", "xi", "ref", "K", "B", "F_task", "F_hat", "sgn", "p"], ["Xdot", "xi_dot"])
    parts = lyapunov_rate(law, d, X, ref, xi, U, terms=True)
    dV = sum(parts.values(), ca.SX(0))
    scale = sum((ca.fabs(t) for t in parts.values()), ca.SX(0))
    out["lyapunov"] = ca.Function("lyapunov", [X, ref, K, B, xi, sgn, F_hat, p],
                                  [lyapunov(d), dV, lyapunov_rate_claimed(d), scale],
                                  ["X", "ref", "K", "B", "xi", "sgn", "F_hat", "p"],
                                  ["V", "dV", "dV_claimed", "dV_scale"])
    return out
