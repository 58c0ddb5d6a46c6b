"""Shared fixtures and helpers for the birthsim test suite.

Fixtures
--------
``lib``      the compiled library (ctypes), once per session
``sym``      the same functions evaluated through CasADi, once per session
``rng``      a numpy Generator seeded from a fixed seed and the test's node id, so that
             every test draws the same numbers whatever the order the tests run in
``sampler``  a :class:`Sampler` of random admissible points (default parameters)
``procs``    a list the test appends the processes it starts to; any still running at the end is killed

Helpers
-------
:class:`Sampler` draws inputs of the generated functions by input name (the names of
``generated/manifest.json``), consistently: joint positions inside the workspace, a
control-model state built from pressures through ``f_pneu``/``k_pneu``, gains from
``gain_tuning`` at a feasible request, a Coulomb direction ``sgn`` in [-1, 1] (held
constant by the control laws), ...

:func:`assert_close` compares with an explicit relative tolerance and an absolute
floor scaled by a stated magnitude; :func:`central_difference` and :func:`rk4` are the
numerical tools of the derivative tests.
"""
from __future__ import annotations

import json
import zlib
from pathlib import Path

import numpy as np
import pytest

import birthsim
from birthsim import valve_maps
from birthsim_models import layout as L
from birthsim_models import params
from birthsim_models.plant import rk4_step

REPO = Path(__file__).resolve().parents[1]
GENERATED = REPO / "generated"
MANIFEST = GENERATED / "manifest.json"

EPS = np.finfo(float).eps
FD_STEP = EPS ** (1.0 / 3.0)   # relative step of a central difference (error ~ eps^(2/3))
SEED = 20180326

# Table 3 strokes l1 = 0.2 m, l2 = 0.4 m (NOTES 1: the "m^2" unit is a slip): |y_i| <= l_i/2.
HALF_STROKE = np.array([0.1, 0.2])
V_MAX = 0.5                    # m/s, piston speeds drawn in [-V_MAX, V_MAX]
P_RANGE = (1.0e5, 7.0e5)       # Pa absolute, 1-7 bar (Fig. 5 range, NOTES 2)
T_RANGE = (280.0, 330.0)       # K


def manifest_function_names() -> list[str]:
    """The function names of generated/manifest.json (read at collection time)."""
    return [f["name"] for f in json.loads(MANIFEST.read_text())["functions"]]


# --------------------------------------------------------------------------- fixtures

@pytest.fixture
def procs():
    started = []
    yield started
    for p in started:                     # never leave a process behind, even on failure
        if p.poll() is None:
            p.kill()
            p.wait(timeout=10)


@pytest.fixture(scope="session")
def lib():
    return birthsim.load()


@pytest.fixture(scope="session")
def sym():
    return birthsim.load(generated=False)


@pytest.fixture
def rng(request):
    return np.random.default_rng([SEED, zlib.crc32(request.node.nodeid.encode())])


@pytest.fixture
def sampler(lib, rng):
    return Sampler(lib, rng)


# --------------------------------------------------------------------------- sampling

def perturbed_params(rng, rel: float = 0.02, base: np.ndarray | None = None) -> np.ndarray:
    """Every parameter of ``base`` (defaults if None) scaled by a factor in [1 - rel, 1 + rel], kept
    inside its bounds; switches (``friction_lugre``) keep their value."""
    base = params.defaults() if base is None else np.asarray(base, float)
    p = base * rng.uniform(1 - rel, 1 + rel, params.N_PARAMS)
    switches = [params.INDEX[q.name] for q in params.PARAMS if q.choices]
    p[switches] = base[switches]
    lo = np.array([q.lo for q in params.PARAMS])
    hi = np.array([q.hi for q in params.PARAMS])
    return params.validate(np.clip(p, lo, hi))


def lugre_params(**overrides) -> np.ndarray:
    """The default parameters with the plant's LuGre friction law switched on (friction_lugre = 1)."""
    return params.pack({"friction_lugre": 1.0, **overrides})


class Sampler:
    """Random admissible inputs of the generated functions, by manifest input name.

    ``p`` is the parameter vector the points must be admissible for (defaults if None);
    every library call made while sampling uses it.
    """

    def __init__(self, lib, rng, p=None, valve_map=None):
        self.lib = lib
        self.rng = rng
        self.p = params.defaults() if p is None else np.asarray(p, float)
        self.P_ = params.as_dict(self.p)
        self.valve_map = valve_maps.default() if valve_map is None else valve_map   # a birthsim.valve_maps.ValveMap

    def u(self, lo, hi, n=None):
        return self.rng.uniform(lo, hi, n)

    # --- mechanics -------------------------------------------------------------------
    def q(self, inset: float = 0.0) -> np.ndarray:
        """(y1, y2) spanning the strokes, inside the workspace (all margins > inset)."""
        half = np.array([self.P_["l1"], self.P_["l2"]]) / 2
        for _ in range(1000):
            q = self.rng.uniform(-half, half)
            if np.all(self.lib.workspace_margins(q=q, p=self.p) > inset):
                return q
        raise RuntimeError("no admissible joint position found")

    def qdot(self) -> np.ndarray:
        return self.u(-V_MAX, V_MAX, 2)

    def pressures(self) -> np.ndarray:
        return self.u(*P_RANGE, 4)

    def temperatures(self) -> np.ndarray:
        return self.u(*T_RANGE, 4)

    def zb(self) -> np.ndarray:
        """LuGre bristle deflections (zb1, zb2), within +/- F_s / sigma0 (their steady range)."""
        return self.u(-1.0, 1.0, 2) * np.array([self.P_["F_s1"], self.P_["F_s2"]]) / self.P_["sigma0"]

    def x(self) -> np.ndarray:
        """Plant state (y1, y2, v1, v2, P_p1, P_n1, P_p2, P_n2, T_p1, T_n1, T_p2, T_n2, zb1, zb2)."""
        return np.concatenate([self.q(), self.qdot(), self.pressures(), self.temperatures(), self.zb()])

    def pos(self) -> np.ndarray:
        return self.lib.fkm(q=self.q(), p=self.p)

    def pos_jet(self) -> np.ndarray:
        """2x4 Cartesian jet [pos, dpos, ddpos, dddpos]."""
        return np.column_stack([self.pos(), self.u(-0.2, 0.2, 2), self.u(-2, 2, 2), self.u(-20, 20, 2)])

    # --- pneumatics, valves, control model ---------------------------------------------
    def voltages(self) -> np.ndarray:
        return self.u(0.0, 10.0, 4)

    def chamber_flows(self) -> np.ndarray:
        return self.u(-3e-3, 3e-3, 4)

    def virtual_flows(self) -> np.ndarray:
        """(q_mA2, q_mT2, q_mA1, q_mT1), kg/s."""
        return self.u(-2e-3, 2e-3, 4)

    def X(self, q=None, qdot=None, P=None) -> np.ndarray:
        """Control-model state (y2, v2, F_pneu2, K_pneu2, y1, v1, F_pneu1, K_pneu1), eq. (20),
        built from pressures through f_pneu (eq. 8) and k_pneu (eq. 15)."""
        q = self.q() if q is None else np.asarray(q, float)
        qdot = self.qdot() if qdot is None else np.asarray(qdot, float)
        P = self.pressures() if P is None else np.asarray(P, float)
        F = self.lib.f_pneu(P=P, p=self.p).F_pneu
        K = self.lib.k_pneu(q=q, P=P, p=self.p)
        return np.array([q[1], qdot[1], F[1], K[1], q[0], qdot[0], F[0], K[0]])

    def X_full(self, q=None, qdot=None, P=None) -> np.ndarray:
        """Full control-model state (layout cmf_state: y1, y2, v1, v2, F_pneu1, F_pneu2,
        K_pneu1, K_pneu2), K_pneu on the effective lengths (k_pneu_full)."""
        q = self.q() if q is None else np.asarray(q, float)
        qdot = self.qdot() if qdot is None else np.asarray(qdot, float)
        P = self.pressures() if P is None else np.asarray(P, float)
        F = self.lib.f_pneu(P=P, p=self.p).F_pneu
        K = self.lib.k_pneu_full(q=q, P=P, p=self.p)
        return np.concatenate([q, qdot, F, K])

    def meas(self) -> np.ndarray:
        """(y1, y2, v1, v2, P_p1, P_n1, P_p2, P_n2)."""
        return np.concatenate([self.q(), self.qdot(), self.pressures()])

    def ref(self, q_d=None) -> np.ndarray:
        """(y_d1, v_d1, a_d1, j_d1, y_d2, v_d2, a_d2, j_d2, K_pneud1, dK_pneud1, K_pneud2, dK_pneud2)."""
        q_d = self.q() if q_d is None else q_d
        jet = lambda: [self.u(-0.3, 0.3), self.u(-3, 3), self.u(-30, 30)]
        return np.array([q_d[0], *jet(), q_d[1], *jet(),
                         self.u(500, 5000), self.u(-2000, 2000), self.u(500, 5000), self.u(-2000, 2000)])

    # --- closed-loop stiffness tuning (section 6) --------------------------------------
    def K_cart(self) -> np.ndarray:
        """(K_clx, K_cly) in 1000-3000 N/m (the range of sections 7.1, 7.2)."""
        return self.u(1000.0, 3000.0, 2)

    def B_bound(self, q, K_cart) -> np.ndarray:
        """Smallest feasible (B_cl1, B_cl2) of eq. (64) at q, from gain_tuning's margins at B = 0."""
        return -self.lib.gain_tuning(q=q, K_cart=K_cart, B_cl=np.zeros(2), p=self.p).margins[2:4]

    def B_cl(self, q, K_cart) -> np.ndarray:
        """A feasible damping request: 1.05 to 2 times the eq. (64) bound."""
        return self.B_bound(q, K_cart) * self.u(1.05, 2.0, 2)

    def gains(self, q=None) -> np.ndarray:
        """(C1, C2, C5, C6) of eq. (63) for a random feasible request at q."""
        q = self.q() if q is None else q
        K = self.K_cart()
        g = self.lib.gain_tuning(q=q, K_cart=K, B_cl=self.B_cl(q, K), p=self.p)
        C = np.array([g.C1, g.C2, g.C5, g.C6], dtype=float)
        assert np.all(C > 0), C
        return C

    def sched(self, q_d) -> np.ndarray:
        """(K_clx, K_cly, B_cl1, B_cl2, K_clxy), feasible at the reference position q_d.

        K_clxy up to 0.3 sqrt(K_clx K_cly), so K_cart stays positive definite; the paper's
        laws do not read it, the full-model controller renders it.
        """
        K = self.K_cart()
        return np.concatenate([K, self.B_cl(q_d, K), [self.u(-0.3, 0.3) * np.sqrt(K[0] * K[1])]])

    # --- by manifest input name ------------------------------------------------------
    def input(self, name: str, ctx: dict) -> np.ndarray:
        """One input named as in the manifest; ``ctx`` holds the inputs drawn before it."""
        q_ref = lambda: (np.array([ctx["ref"][0], ctx["ref"][4]]) if "ref" in ctx
                         else ctx["q"] if "q" in ctx else self.q())
        draw = {
            "q": self.q,
            "pos": self.pos,
            "qdot": self.qdot,
            "zb": self.zb,
            "P": self.pressures,
            "x": self.x,
            "U": self.voltages,
            "q_m": self.chamber_flows,
            "q_AT": self.virtual_flows,
            "F_cart": lambda: self.u(-50.0, 50.0, 2),
            "h": lambda: np.array(1e-4),
            "X": self.X_full if ctx.get("_function", "").startswith("full_") else self.X,
            "u": self.virtual_flows,
            "ref": self.ref,
            "C": lambda: self.gains(q_ref()),
            "xi": lambda: self.u(-0.5, 0.5, int(np.prod(ctx.get("_shape", (2,))))),   # the law's integrators
            "F_hat": lambda: self.u(-50.0, 50.0, 2),                 # an observed push, up to Table 4's 50 N
            "K_pneud": lambda: self.u(1000.0, 8000.0, 2),            # pneumatic stiffness references (N/m)
            "sgn": lambda: self.u(-1.0, 1.0, 2),
            # the anti-windup stage (models/antiwindup.py): the law's rates, its flows' sensitivity to xi1, xi2,
            # and the inverse map's requested and deliverable flows, half of them clipped (a saturating valve)
            "xi_rate": lambda: self.u(-50.0, 50.0, int(np.prod(ctx.get("_shape", (4,))))),
            "dq_dxi": lambda: self.u(-1e-4, 1e-4, int(np.prod(ctx.get("_shape", (8,))))).reshape(
                ctx.get("_shape", (8,)), order="F"),
            "q_req": self.chamber_flows,
            "q_sat": lambda: ctx["q_req"] * np.where(self.u(0.0, 1.0, ctx["q_req"].size) < 0.5, 1.0, 0.5),
            "v_sgn": lambda: np.array(self.u(1e-3, 2e-2)),          # the Kalman estimator's smoothing (m/s)
            "sched": lambda: self.sched(q_ref()),
            "meas": self.meas,
            "K_cart": self.K_cart,
            "B_cl": lambda: self.B_cl(ctx["q"], ctx["K_cart"]),
            "K_clxy": lambda: self.u(-0.3, 0.3) * np.sqrt(ctx["K_cart"][0] * ctx["K_cart"][1]),
            "pos_jet": self.pos_jet,
            "p": lambda: self.p,
            "valve_map": lambda: self.valve_map.vector,
        }
        if name not in draw:
            pytest.fail(f"no sampler for input {name!r}: add one to tests/conftest.py")
        return np.asarray(draw[name](), dtype=float)

    def inputs_for(self, fn) -> dict:
        """All inputs of a library function (``fn.inputs`` = [(name, shape)]), p included."""
        ctx: dict = {"_function": fn.name}
        for name, shape in fn.inputs:
            ctx["_shape"] = shape
            ctx[name] = self.input(name, ctx)
        del ctx["_function"], ctx["_shape"]
        return ctx


# --------------------------------------------------------------------------- numerics

def assert_close(actual, desired, rtol, scale=0.0, what=""):
    """|actual - desired| <= rtol (|desired| + scale), element-wise; both must be finite.

    ``scale`` (broadcast against the arrays) is the magnitude the absolute floor is
    relative to: a typical size of the quantity, so that entries that happen to be near
    zero are not held to a relative bound they cannot meet.
    """
    a, d = np.asarray(actual, float), np.asarray(desired, float)
    assert a.shape == d.shape, f"{what}: shape {a.shape} != {d.shape}"
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(d)), f"{what}: non-finite values\n{a}\n{d}"
    tol = rtol * (np.abs(d) + scale)
    err = np.abs(a - d)
    bad = err > tol
    if np.any(bad):
        ratio = np.where(tol > 0, err / np.where(tol > 0, tol, 1.0), np.where(err > 0, np.inf, 0.0))
        i = np.unravel_index(np.argmax(ratio), err.shape)
        raise AssertionError(
            f"{what}: {int(bad.sum())} of {bad.size} entries differ beyond rtol={rtol:g} "
            f"(scale {np.max(scale) if np.size(scale) else scale!r}); worst at {i}: "
            f"actual {a[i]!r}, desired {d[i]!r}, |diff| {err[i]:.3e} > tol {tol[i]:.3e}")


def central_difference(f, x0, steps):
    """Jacobian of f at x0 by central differences, column j with step steps[j]."""
    x0 = np.asarray(x0, float)
    cols = []
    for j, h in enumerate(np.broadcast_to(steps, x0.shape)):
        e = np.zeros_like(x0)
        e[j] = h
        cols.append((np.asarray(f(x0 + e)) - np.asarray(f(x0 - e))) / (2 * h))
    return np.stack(cols, axis=-1)


# One classical Runge-Kutta step of x' = f(x) (dt may be negative): the models' own, plain arithmetic.
rk4 = rk4_step


def advance_reference(ref, t):
    """The reference vector (layout ref) at time t, consistently with its rates.

    Eq. (22): the joint references are C^3 with a constant jerk over [0, t]
    (y_d(t) = y_d + v_d t + a_d t^2/2 + j_d t^3/6, ...), the stiffness references C^1 with a
    constant rate (K_pneud(t) = K_pneud + dK_pneud t).
    """
    r = np.array(ref, dtype=float)
    for i in (0, 4):
        y, v, a, j = ref[i:i + 4]
        r[i:i + 3] = (y + v * t + a * t**2 / 2 + j * t**3 / 6, v + a * t + j * t**2 / 2, a + j * t)
    r[8] = ref[8] + ref[9] * t
    r[10] = ref[10] + ref[11] * t
    return r


def paper_geometry(q, P=None):
    """The paper's closed forms in numpy, at joint position q = (y1, y2):

    r4 = y1 + k1, r2 = y2 + k2 (eq. 10); theta1, theta3, theta5 (eq. 2);
    cos(theta1 - gamma3) and cos(theta5) as square roots (eq. 7).
    """
    P = params.as_dict(params.defaults()) if P is None else P
    d3, d6 = P["d3"], P["d6"]
    r4, r2 = q[0] + P["k1"], q[1] + P["k2"]
    th1 = P["gamma3"] - np.arcsin((r4**2 - d3**2 - d6**2) / (2 * d3 * d6))
    th3 = -np.arcsin((r4**2 + d3**2 - d6**2) / (2 * r4 * d3))
    th5 = np.arcsin((r4**2 + d6**2 - d3**2) / (2 * r4 * d6))
    c13 = np.sqrt(1 - ((r4**2 - d3**2 - d6**2) / (2 * d3 * d6)) ** 2)
    c5 = np.sqrt(1 - ((r4**2 - d3**2 + d6**2) / (2 * r4 * d6)) ** 2)
    return r4, r2, th1, th3, th5, c13, c5


def gain_vector(C, p=None):
    """(C1, ..., C8) of eq. (56): C1, C2, C5, C6 from the tuning input C, the rest from p."""
    P = params.as_dict(params.defaults() if p is None else p)
    return np.array([C[0], C[1], P["C3"], P["C4"], C[2], C[3], P["C7"], P["C8"]])


# --------------------------------------------------------------------------- references of earlier sources

# What the reference files of tests/data were recorded without: the parameters added since (in the table,
# each at its default but the full-model controller's switch, off as it was then), and the log elements
# of the external-force observer (its states and its estimate).
ADDED_PARAMS = {"ctl_obs_bw": None, "ctl_full_obs": 0.0, "ctl_bs_obs": None,
                # the anti-windup stage (models/antiwindup.py): off, as the earlier laws
                "ctl_antiwindup": 0.0, "ctl_aw_stop_margin": None, "ctl_aw_q_tol": None}
OBSERVER_LOG = ("obs_x", "obs_y", "F_hat_x", "F_hat_y")


def previous_params(p_old) -> np.ndarray:
    """A parameter vector of the table before :data:`ADDED_PARAMS`, in today's order (defaults inserted)."""
    old = [n for n in params.NAMES if n not in ADDED_PARAMS]
    p_old = np.asarray(p_old, float)
    assert p_old.size == len(old), (p_old.size, len(old))
    p = params.defaults()
    for n, v in zip(old, p_old, strict=True):
        p[params.INDEX[n]] = v
    for n, v in ADDED_PARAMS.items():
        if v is not None:
            p[params.INDEX[n]] = v
    return p


def previous_log_columns() -> list[int]:
    """Today's log columns that the earlier sources' logs had, in their order (not the observer's, nor the
    anti-windup flags of models/antiwindup.py)."""
    return [i for i, n in enumerate(L.LOG.names) if n not in OBSERVER_LOG and n not in L.AW.names]


def previous_inputs(fn, given: dict) -> dict:
    """Recorded inputs of ``fn`` in today's shapes: ``xi`` padded with the observer's states (0), an external
    force the earlier sources had no input for (``F_hat``, ``F_cart`` of the full model) 0, ``p`` of the
    earlier table mapped by :func:`previous_params`."""
    out = {}
    for name, shape in fn.inputs:
        if name not in given and name in ("p", "valve_map"):
            continue
        size = int(np.prod(shape))
        v = np.asarray(given.get(name, np.zeros(size)), float)
        if name == "p" and v.size != size:
            v = previous_params(v)
        out[name] = np.r_[v.ravel(), np.zeros(size - v.size)] if v.size < size and v.ndim <= 1 else v
    return out


def casadi_rows(f, *args):
    """The CasADi Function ``f`` at each row of ``args`` (arrays (N, n)), in one mapped call: one (N, rows, cols)
    array per output ((N, rows) for a column output)."""
    N = args[0].shape[0]
    out = f.map(N)(*[a.T for a in args])
    out = out if isinstance(out, (list, tuple)) else [out]
    res = []
    for i, o in enumerate(out):
        c = f.size_out(i)[1]
        a = np.array(o)                                      # (rows, cols * N): the points side by side
        blocks = np.stack([a[:, k * c:(k + 1) * c] for k in range(N)])
        res.append(blocks[:, :, 0] if c == 1 else blocks)
    return res
