"""The fast paths of the simulator hold the numbers of the paths they replace.

1. One plant step per friction law: ``plant_step_eq9`` and ``plant_step_lugre`` evaluate
   their own law only; each gives, bit for bit, what ``plant_step`` (both laws, the
   parameter ``friction_lugre`` picks) gives for that parameter value, and the C driver
   (``birthsim_plant_advance``, ``birthsim_simulate``) steps with the one of the run's
   parameter.
2. The specialised valve-map kernels (``codegen/c/birthsim_vmap.c``) give, bit for bit, what
   the general kernels they replace gave (``tests/data/vmap_kernel_main.c``, compiled here
   with the library's flags), on maps of every kind the layout takes (uniform, non-uniform,
   mixed, the smallest 2 x 2 and the largest U_MAX x P_MAX grid) at random points, grid
   nodes, one ulp either side of them, outside the grid (clamped), at +/-0, +/-inf and NaN.
3. The algebraic kinematics (``models/kinematics.py``: sin theta1, cos theta1 and the IKM
   from square roots, no asin, sin, cos of a joint angle) give the numbers of the angle
   forms, and the point-mass form of eq. (5) (``dynamics.forward_dynamics``) the numbers of
   the Lagrangian's M^-1 (f - C - G): against eq. (2)-(4) written with the angles, and
   against every generated function and six closed-loop runs of the sources before the change
   (``tests/data/main_reference.npz``, ``tests/data/record_main_reference.py``), 1e-12
   relative.  Where a run is so ill-conditioned that a change of one ulp in a parameter
   moves it by more (the 60 s disturbance run, eq. 9: its valve sits in the dead band of
   the map, where the inverse's slope is huge), the bound is that sensitivity, measured
   here with the same code.
"""
from __future__ import annotations

import ctypes

import numpy as np
import pytest

import subprocess
import sys

from birthsim import valve_maps
from birthsim_codegen import build
from birthsim_models import layout as L
from birthsim_models import params
from birthsim_models import valve_data as D

import casadi as ca

from birthsim import scenario, sim
from birthsim_models import kinematics as kin
from birthsim_models._sym import ParamView, p_sym

from conftest import (GENERATED, REPO, Sampler, lugre_params, perturbed_params, previous_inputs,
                      previous_log_columns)

sys.path.insert(0, str(REPO / "tests" / "data"))
import record_main_reference as main_ref  # noqa: E402

N_POINTS = 200
LAWS = {"eq9": params.defaults, "lugre": lugre_params}


def _bits(a) -> bytes:
    return np.ascontiguousarray(np.asarray(a, float)).tobytes()


# ----------------------------------------------------------------------------- 1. friction law per run

@pytest.mark.parametrize("law", LAWS)
def test_plant_step_of_one_law_is_plant_step(lib, rng, law):
    """plant_step_<law> == plant_step bit for bit at random states (default and perturbed
    parameters of that law), including states at rest (v = 0: the laws' kinks)."""
    specialised = getattr(lib, "plant_step_" + law)
    for k in range(N_POINTS):
        p = LAWS[law]() if k % 2 == 0 else perturbed_params(rng, base=LAWS[law]())
        s = Sampler(lib, rng, p=p)
        x = s.x()
        if k % 5 == 0:
            x[L.STATE["qdot"]] = 0.0
        args = dict(x=x, U=s.voltages(), F_cart=s.u(-50.0, 50.0, 2), h=1e-4, p=p)
        assert _bits(specialised(**args)) == _bits(lib.plant_step(**args)), (law, k)


@pytest.mark.parametrize("law", LAWS)
def test_driver_steps_with_the_law_of_its_parameter(lib, rng, law):
    """birthsim_plant_advance (the C driver's step loop) == repeated plant_step, bit for bit."""
    p = LAWS[law]()
    s = Sampler(lib, rng, p=p)
    for _ in range(10):
        x, U, F = s.x(), s.voltages(), s.u(-50.0, 50.0, 2)
        want = x.copy()
        for _ in range(5):
            want = lib.plant_step(x=want, U=U, F_cart=F, h=1e-4, p=p)
        got = x.copy()
        assert lib.driver.plant_advance(5, 1e-4, p, got, U, F) in (0, 5)    # ok or out of model: both step
        assert _bits(got) == _bits(want)


def test_driver_picks_the_step_of_the_law(lib):
    """birthsim_plant_step_fn: plant_step_lugre for friction_lugre = 1, plant_step_eq9 for 0."""
    cdll = lib.driver.cdll
    pick = cdll.birthsim_plant_step_fn
    pick.restype, pick.argtypes = ctypes.c_void_p, [ctypes.POINTER(ctypes.c_double)]
    for law, make in LAWS.items():
        p = np.ascontiguousarray(make())
        want = ctypes.cast(getattr(cdll, "birthsim_plant_step_" + law), ctypes.c_void_p).value
        assert pick(p.ctypes.data_as(ctypes.POINTER(ctypes.c_double))) == want, law


# ----------------------------------------------------------------------------- 2. valve-map kernels

REFERENCE_KERNEL = REPO / "tests" / "data" / "vmap_kernel_main.c"
N_KERNEL_CALLS = 3000
_DP = ctypes.POINTER(ctypes.c_double)


@pytest.fixture(scope="module")
def kernels(lib, tmp_path_factory):
    """{"new": the library's kernels, "old": the reference kernels}: ctypes CDLLs."""
    out = tmp_path_factory.mktemp("vmap") / "libvmap_main.so"
    subprocess.run([build.os.environ.get("CC", "gcc"), *build.CFLAGS, "-shared", "-I", str(GENERATED), "-o",
                    str(out), str(REFERENCE_KERNEL), "-lm"], check=True)
    return {"new": lib.driver.cdll, "old": ctypes.CDLL(str(out))}


def _call(cdll, name, a, b, vmap, outputs):
    """One call of kernel ``name`` on 4-vectors a, b; ``outputs`` says which results are asked for."""
    res = [np.full(4, -7.0) if want else None for want in outputs]
    args = (_DP * 3)(a.ctypes.data_as(_DP), b.ctypes.data_as(_DP), vmap.ctypes.data_as(_DP))
    ress = (_DP * 2)(*[r.ctypes.data_as(_DP) if r is not None else None for r in res])
    assert getattr(cdll, name)(args, ress, None, None, 0) == 0
    return b"".join(r.tobytes() for r in res if r is not None)


def _map_kinds():
    """Maps that exercise every path: the default (uniform grids), coarse uniform, non-uniform
    voltages and pressures, uniform voltages with non-uniform pressures, 2 x 2, the largest grid,
    the default with every grid searched."""
    t = valve_maps.default().table
    U, P, Q = t.U, t.P, t.Q
    idx = sorted(set(range(0, 90, 3)) | set(range(90, 111)) | set(range(111, U.size, 3)) | {U.size - 1})
    rows = sorted(set(range(0, P.size, 2)) | {1, 3, 5})
    U_big, P_big = np.linspace(U[0], U[-1], D.U_MAX), np.linspace(P[0], P[-1], D.P_MAX)
    Q_big = np.array([np.interp(U_big, U, row) for row in Q])            # rows on the fine voltage grid
    Q_big = np.array([np.interp(P_big, P, col) for col in Q_big.T]).T    # columns on the fine pressure grid
    maps = {"default": valve_maps.default(),
            "coarse": valve_maps.ValveMap.from_arrays(U[::4], P[::3], Q[::3, ::4]),
            "nonuniform": valve_maps.ValveMap.from_arrays(U[idx], P[rows], Q[rows][:, idx]),
            "mixed": valve_maps.ValveMap.from_arrays(U[::2], P[rows], Q[rows][:, ::2]),
            "2x2": valve_maps.ValveMap.from_arrays([0.0, 10.0], [1.0e5, 7.0e5], [[-1e-3, 1e-3], [-2e-3, 2e-3]]),
            "largest": valve_maps.ValveMap.from_arrays(U_big, P_big, Q_big)}
    out = {k: np.ascontiguousarray(m.vector) for k, m in maps.items()}
    # uniform grids declared for binary search (the S grid is uniform in every packed map)
    out["searched"] = out["default"].copy()
    out["searched"][[D.HEADER[f"mode_{a}"] for a in ("U", "P", "S", "PI")]] = D.LOOKUP_BINARY
    return out


MAP_KINDS = ("default", "coarse", "nonuniform", "mixed", "2x2", "largest", "searched")
SPECIAL = np.array([0.0, -0.0, np.inf, -np.inf, np.nan])


def _edge_points(grid, lo, hi, rng, n):
    """n values on a grid's axis: nodes, one ulp either side, cell midpoints, random inside and
    beyond the clamp range [lo, hi], the range's ends, +/-0, +/-inf, NaN."""
    nodes = grid
    cand = np.concatenate([nodes, np.nextafter(nodes, np.inf), np.nextafter(nodes, -np.inf),
                           (nodes[1:] + nodes[:-1]) / 2, [lo, hi, np.nextafter(lo, -np.inf), np.nextafter(hi, np.inf)],
                           rng.uniform(lo - 0.2 * (hi - lo), hi + 0.2 * (hi - lo), nodes.size), SPECIAL])
    return rng.choice(cand, n)


@pytest.mark.parametrize("kind", MAP_KINDS)
def test_forward_kernel_is_the_previous_bit_for_bit(kernels, rng, kind):
    vmap = _map_kinds()[kind]
    d, h = D.unpack(vmap), D.unpack(vmap)["header"]
    U = d["U"][:int(h["n_U"])]
    P = d["P"][:int(h["n_P"])]
    us = _edge_points(U, h["U_lo"], h["U_hi"], rng, 4 * N_KERNEL_CALLS).reshape(-1, 4)
    ps = _edge_points(P, h["P_lo"], h["P_hi"], rng, 4 * N_KERNEL_CALLS).reshape(-1, 4)
    for u, p in zip(us, ps, strict=True):
        u, p = np.ascontiguousarray(u), np.ascontiguousarray(p)
        new, old = (_call(kernels[k], "birthsim_vmap_forward", u, p, vmap, (True,)) for k in ("new", "old"))
        assert new == old, (kind, u, p, np.frombuffer(new), np.frombuffer(old))


@pytest.mark.parametrize("kind", MAP_KINDS)
def test_inverse_kernel_is_the_previous_bit_for_bit(kernels, rng, kind):
    """Also requests that land on the sigma grid's nodes and on the saturation (s = +/-1) at the
    pressure grid's nodes, and calls that ask for one of the two outputs only."""
    vmap = _map_kinds()[kind]
    d, h = D.unpack(vmap), D.unpack(vmap)["header"]
    n = int(h["n_PI"])
    PI, qmax, qmin, S = d["PI"][:n], d["QMAX"][:n], d["QMIN"][:n], d["S"][:int(h["n_S"])]
    ps = _edge_points(PI, h["PI_lo"], h["PI_hi"], rng, 4 * N_KERNEL_CALLS)
    j = rng.integers(0, n, ps.size)
    sig = rng.choice(S, ps.size)
    s = np.sign(sig) * sig**2
    q_nodes = np.where(s >= 0, s * qmax[j], -s * qmin[j])        # sigma on its grid, at PI[j]
    q_rand = rng.uniform(1.3 * qmin.min(), 1.3 * qmax.max(), ps.size)
    qs = np.where(rng.uniform(size=ps.size) < 0.3, q_nodes, q_rand)
    ps = np.where(rng.uniform(size=ps.size) < 0.3, PI[j], ps)
    pick = rng.uniform(size=ps.size) < 0.05
    qs[pick] = rng.choice(np.r_[SPECIAL, qmax, -qmin, qmin], pick.sum())
    for k, (q, p) in enumerate(zip(qs.reshape(-1, 4), ps.reshape(-1, 4), strict=True)):
        q, p = np.ascontiguousarray(q), np.ascontiguousarray(p)
        outputs = ((True, True), (True, False), (False, True))[k % 3]
        new, old = (_call(kernels[c], "birthsim_vmap_inverse", q, p, vmap, outputs) for c in ("new", "old"))
        assert new == old, (kind, q, p, outputs, np.frombuffer(new), np.frombuffer(old))


def test_the_kernel_test_sees_a_difference(kernels, rng):
    """The comparison above can fail: one flow entry changed by one ulp changes the result's bits."""
    vmap = _map_kinds()["default"].copy()
    u, p = np.full(4, 7.3), np.full(4, 4.2e5)
    before = _call(kernels["new"], "birthsim_vmap_forward", u, p, vmap, (True,))
    k = D.OFFSET["Q"] + int(7.3 / 0.05) + int((4.2e5 - 1e5) / 5e3) * D.U_MAX
    vmap[k] = np.nextafter(vmap[k], np.inf)
    assert _call(kernels["new"], "birthsim_vmap_forward", u, p, vmap, (True,)) != before


# ----------------------------------------------------------------------------- 3. algebraic kinematics

MAIN_REFERENCE = REPO / "tests" / "data" / "main_reference.npz"
RTOL = 1e-12


def test_theta1_sin_cos_are_the_angle_forms(lib, rng):
    """theta1_sin_cos == (sin, cos) of theta1 = gamma3 - asin(s1) (eq. 2) and fkm == eq. (3) with
    that angle over the stroke (default and perturbed parameters), to rounding; ikm (eq. 4)
    inverts fkm."""
    q, p = ca.SX.sym("q", 2), p_sym()
    P = ParamView(p)
    s1, _, _ = kin.arcsin_args(q, P)
    theta1 = P.gamma3 - ca.asin(s1)
    _, r2 = kin.lengths(q, P)
    f = ca.Function("f", [q, p], [ca.vertcat(*kin.theta1_sin_cos(q, P)), ca.vertcat(ca.sin(theta1), ca.cos(theta1)),
                                  kin.fkm(q, P), r2 * ca.vertcat(ca.sin(theta1), -ca.cos(theta1))])
    for k in range(300):
        p_k = params.defaults() if k % 2 == 0 else perturbed_params(rng)
        qk = Sampler(lib, rng, p=p_k).q()
        a, b, c, d = (np.asarray(v).ravel() for v in f(qk, p_k))
        assert np.max(np.abs(a - b)) <= 4e-16, (qk, a, b)
        assert np.max(np.abs(c - d)) <= 1e-15 * np.max(np.abs(d)), (qk, c, d)
        assert np.max(np.abs(lib.ikm(pos=c, p=p_k) - qk)) <= 1e-14, qk


def _reference_functions():
    ref = np.load(MAIN_REFERENCE)
    return sorted({tuple(k.split("/")[1:3]) for k in ref.files if k.startswith("fn/")})


@pytest.mark.parametrize("law, name", _reference_functions())
def test_function_agrees_with_the_previous_sources(lib, law, name):
    """Every generated function of the previous sources at its recorded points: 1e-12 relative to
    the largest entry of each output over the points (entries that are 0 analytically, such as
    M12, are rounding noise)."""
    ref = np.load(MAIN_REFERENCE)
    p = _previous_model(params.defaults() if law == "eq9" else lugre_params())
    pre = f"fn/{law}/{name}/"
    ins = {k[len(pre) + 3:]: ref[k] for k in ref.files if k.startswith(pre + "in/")}
    outs = {k[len(pre) + 4:]: ref[k] for k in ref.files if k.startswith(pre + "out/")}
    fn = getattr(lib, name)
    n = next(iter(outs.values())).shape[0]
    for i in range(n):
        got = fn(**previous_inputs(fn, {k: v[i] for k, v in ins.items()}), p=p)
        for o_name, want in outs.items():
            g = np.asarray(got[o_name] if len(outs) > 1 else got, float)
            g = g[:want.shape[1]] if want.ndim == 2 and g.shape != want.shape[1:] else g    # xi_dot: the force loops'
            assert np.all(np.abs(g - want[i]) <= RTOL * np.max(np.abs(want))), (name, o_name, i, g, want[i])


# Since the reference was recorded: the controllers' state xi gained the external-force observer's two
# states after the force integrators (layout xi, models/observer.py), the full-model functions an
# external-force input (F_hat, F_cart), and the full-model controller differentiates along the observed
# force (ctl_full_obs = 1).  The previous sources are these with the observer's states at 0, no force
# and ctl_full_obs = 0: held to them at 1e-12, so what the observer changes is that switch alone.  Likewise
# every controller's anti-windup stage (models/antiwindup.py) came after: ctl_antiwindup = 0 is the previous law.
def _previous_model(p):
    p = np.array(p, float)
    p[params.INDEX["ctl_full_obs"]] = 0.0
    p[params.INDEX["ctl_antiwindup"]] = 0.0
    return p


def _previous_columns():
    """The log columns of the previous sources: today's without the observer's states and estimate."""
    return previous_log_columns()


def _rel(a, b, scale):
    return np.abs(a - b) / (scale + 1e-300)


@pytest.mark.parametrize("run", main_ref.RUNS, ids=[main_ref.run_key(*r) for r in main_ref.RUNS])
def test_run_agrees_with_the_previous_sources(lib, run):
    """The logs of the previous sources' closed-loop runs (every RUN_EVERY-th row): each column
    within 1e-12 of its largest magnitude, or, where the run itself moves more under a change
    of one ulp in gamma3 or in the mass M (same code; gamma3 enters the kinematics, M every
    acceleration: the two places the rewrites since that reference changed rounding), within
    10 times that."""
    name, overrides, controller = run
    want = np.load(MAIN_REFERENCE)["run/" + main_ref.run_key(*run)]
    overrides = [*overrides, "ctl_params.ctl_full_obs=0", "ctl_params.ctl_antiwindup=0"]   # the previous sources
    cols = _previous_columns()
    got = sim.simulate(lib, scenario.load(name, overrides), controller,
                       progress=False).log[::main_ref.RUN_EVERY][:, cols]
    assert got.shape == want.shape
    scale = np.max(np.abs(want), axis=0)
    err = _rel(got, want, scale).max(axis=0)
    if np.all(err <= RTOL):
        return
    sensitivity = np.zeros_like(err)
    for moved_param in ("gamma3", "M"):
        v = float(np.nextafter(params.defaults()[params.INDEX[moved_param]], np.inf))
        moved = sim.simulate(lib, scenario.load(name, [*overrides, f"params.{moved_param}={v!r}"]), controller,
                             progress=False).log[::main_ref.RUN_EVERY][:, cols]
        sensitivity = np.maximum(sensitivity, _rel(moved, got, scale).max(axis=0))
    bad = err > np.maximum(RTOL, 10 * sensitivity)
    assert not bad.any(), {L.LOG.names[cols[c]]: (err[c], sensitivity[c]) for c in np.flatnonzero(bad)}
