"""The windowed (bisection) metrics give the same numbers, bit for bit, as the mask-based ones they replaced.

The reference implementations below are the previous :mod:`birthsim.transients` and
:func:`birthsim.metrics.stiffness` as they were (a boolean mask over the whole run per window,
eq. 68 over the whole run); they are compared on real runs: the Monte Carlo sweep's disturbance
scenario with drawn plants for every controller, and the tracking scenario (reference steps).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from birthsim import metrics, scenario, sim, transients
from birthsim_models import controller_table
from birthsim_models import layout as L
from birthsim_models import params as _params

T = transients


# --------------------------------------------------------------------------- the reference (mask-based)

def ref_step_response(t, y, t0, t_end, y0, final_window, target=None, min_step=0.0):
    t, y = np.asarray(t, float), np.asarray(y, float)
    w = (t >= t0) & (t < t_end)
    fw = (t >= t_end - final_window) & (t < t_end)
    out = {"step": None, "final": None, "overshoot_pct": None, "rise_time_s": None, "settling_time_s": None,
           "ss_error": None}
    if not w.any() or not fw.any():
        return out
    y_f = float(np.mean(y[fw]))
    out["final"] = y_f
    out["step"] = y_f - y0
    if target is not None:
        out["ss_error"] = y_f - float(target)
    if not abs(y_f - y0) > min_step or not math.isfinite(y_f):
        return out
    tw, u = t[w], (y[w] - y0) / (y_f - y0)
    out["overshoot_pct"] = 100.0 * max(0.0, float(np.max(u)) - 1.0)
    hit = [np.flatnonzero(u >= lev) for lev in T.RISE]
    if hit[0].size and hit[1].size:
        out["rise_time_s"] = (T._crossing(tw, u, int(hit[1][0]), T.RISE[1])
                              - T._crossing(tw, u, int(hit[0][0]), T.RISE[0]))
    outside = np.flatnonzero(np.abs(u - 1.0) > T.BAND)
    if outside.size == 0:
        out["settling_time_s"] = 0.0
    elif outside[-1] < u.size - 1:
        k = int(outside[-1]) + 1
        edge = 1.0 + T.BAND * np.sign(u[k - 1] - 1.0)
        out["settling_time_s"] = T._crossing(tw, u, k, edge) - float(t0)
    return out


def ref_expected_positions(lib, res):
    p = res.scenario.p_ctl()
    n = res.n
    ref = res.inputs.ref[:n]
    q_d = L.REF.take(ref, ("y_d1", "y_d2"))
    J = lib.jacobian.batch(q=q_d, p=p)
    F = res.inputs.fext[:n]
    Fe = np.einsum("nij,ni->nj", J, F)
    K_cl = L.GAINS.take(res.cols("gains"), "K_cl")
    y_exp = q_d + Fe / K_cl
    sched = res.inputs.sched[:n]
    Kx, Ky, Kxy = (L.SCHED.take(sched, k) for k in ("K_clx", "K_cly", "K_clxy"))
    K_cart = np.stack([np.stack([Kx, Kxy], -1), np.stack([Kxy, Ky], -1)], -2)
    c_exp = res.inputs.jet[:n, :, 0] + np.linalg.solve(K_cart, F[..., None])[..., 0]
    return y_exp, c_exp


def ref_plateaus(lib, res):
    sc, t, n = res.scenario, res.t, res.n
    if not res.inputs.plateaus or n == 0:
        return []
    ramp, rest = float(sc.force.ramp), float(sc.force.rest)
    F = res.inputs.fext[:n]
    d = res.pos - res.inputs.jet[:n, :, 0]
    _, c_exp = ref_expected_positions(lib, res)
    d_exp = c_exp - res.inputs.jet[:n, :, 0]
    out = []
    for pl in res.inputs.plateaus:
        if pl.t_end > t[-1] + 1e-12:
            continue
        t0 = pl.t_on - ramp
        pre = (t >= max(t0 - rest, 0.0)) & (t < t0)
        fin = (t >= pl.t_start) & (t < pl.t_end)
        if not pre.any() or not fin.any():
            continue
        for i, ax in enumerate("xy"):
            dF = float(F[fin, i].mean() - F[pre, i].mean())
            if abs(dF) < T.FORCE_STEP_MIN:
                continue
            r = ref_step_response(t, d[:, i], t0, pl.t_end, float(d[pre, i].mean()), pl.t_end - pl.t_start,
                                  float(d_exp[fin, i].mean()), T.DISP_STEP_MIN)
            mm = lambda v: None if v is None else 1e3 * v      # noqa: E731
            out.append({"index": pl.index, "direction": pl.direction, "axis": ax, "t_step": float(t0),
                        "ramp_s": ramp, "dF_N": dF, "step_mm": mm(r["step"]),
                        "overshoot_pct": r["overshoot_pct"], "rise_time_s": r["rise_time_s"],
                        "settling_time_s": r["settling_time_s"], "ss_error_mm": mm(r["ss_error"])})
    return out


def ref_reference_steps(lib, res):
    sc, t, n = res.scenario, res.t, res.n
    if n < 2:
        return []
    dt = float(sc.dt_control)
    jet, ref = res.inputs.jet[:n], res.inputs.ref[:n]
    K = getattr(lib, controller_table.lookup(res.controller).k_pneu).batch(q=res.state("q"), P=res.state("P"),
                                                                        p=res.scenario.p_ctl())
    sig = [(nm, "mm", 1e3, jet[:, i, 0], jet[:, i, 1], res.pos[:, i], T.FLAT_SPEED, T.STEP_MIN_POS)
           for i, nm in enumerate(("x_c", "y_c"))]
    for j in (1, 2):
        sig.append((f"K_pneu{j}", "N/m", 1.0, L.REF.take(ref, f"K_pneud{j}"), L.REF.take(ref, f"dK_pneud{j}"),
                    K[:, j - 1], T.FLAT_K_RATE, T.STEP_MIN_K))
    out = []
    for name, unit, scale, r, rate, y, flat, least in sig:
        hs = T.holds(r, rate, dt, flat)
        k = 0
        for (a0, a1), (b0, b1) in zip(hs[:-1], hs[1:], strict=True):
            t0 = float(t[a1 - 1])
            lev0, lev1 = float(r[a1 - 1]), float(r[b1 - 1])
            if t0 < sc.settle or abs(lev1 - lev0) < least:
                continue
            w = min(T.FINAL_WINDOW_S, 0.5 * (a1 - a0) * dt, 0.5 * (b1 - b0) * dt)
            pre = (t > t0 - w) & (t <= t0)
            t_end = float(t[b1 - 1]) + dt
            res_ = ref_step_response(t, y, t0, t_end, float(y[pre].mean()), w, lev1, 0.0)
            sc_ = lambda v, s=scale: None if v is None else s * v     # noqa: E731
            out.append({"signal": name, "index": k, "unit": unit, "t_step": t0, "move_s": float(t[b0]) - t0,
                        "from": scale * lev0, "to": scale * lev1, "step": sc_(res_["step"]),
                        "overshoot_pct": res_["overshoot_pct"], "rise_time_s": res_["rise_time_s"],
                        "settling_time_s": res_["settling_time_s"], "ss_error": sc_(res_["ss_error"])})
            k += 1
    return out


def ref_stiffness(res):
    out = []
    t = res.t
    q, p, m = res.state("q"), res.scenario.p_plant(), res.scenario.limits.stop_margin
    h1, h2 = p[_params.INDEX["l1"]] / 2, p[_params.INDEX["l2"]] / 2
    contact = (q[:, 0] >= h1 - m) | (q[:, 0] <= -h1 + m) | (q[:, 1] >= h2 - m) | (q[:, 1] <= -h2 + m)
    tol = res.scenario.p_ctl()[_params.INDEX["ctl_aw_q_tol"]]
    q_req, q_sat = res.cols("q_req"), res.cols("q_sat")
    sat = (np.abs(q_req - q_sat) > tol * np.abs(q_sat)).any(axis=1)
    for pl in res.inputs.plateaus:
        w = (t >= pl.t_start) & (t < pl.t_end)
        if not w.any():
            continue
        on = (t >= pl.t_on) & (t < pl.t_end)
        d = res.pos[w] - res.inputs.jet[: res.n, :, 0][w]
        F = res.inputs.fext[: res.n][w]
        K_cl = L.GAINS.take(res.cols("gains")[w][0], "K_cl")
        tau = float(max(pl.B_cl1 / K_cl[0], pl.B_cl2 / K_cl[1]))
        entry = {"index": pl.index, "direction": pl.direction, "t_start": pl.t_start, "t_end": pl.t_end,
                 "tau_s": tau, "settled": bool(pl.t_start - pl.t_on >= metrics.SETTLED_TAUS * tau),
                 "end_stop": bool(contact[on].any()), "stop_s": float(contact[on].sum() * res.scenario.dt_control),
                 "saturated": bool(sat[w].sum() > res.scenario.limits.sat_share_max * w.sum()),
                 "sat_s": float(sat[w].sum() * res.scenario.dt_control),
                 "K_set_x": pl.K_set_x, "K_set_y": pl.K_set_y, "B_cl1": pl.B_cl1, "B_cl2": pl.B_cl2,
                 "F_x": float(F[:, 0].mean()), "F_y": float(F[:, 1].mean()),
                 "dx_mm": 1e3 * float(d[:, 0].mean()), "dy_mm": 1e3 * float(d[:, 1].mean())}
        for ax, i in (("x", 0), ("y", 1)):
            rest = pl.rest_x if ax == "x" else pl.rest_y
            wr = (t >= rest[0]) & (t < rest[1]) if rest else np.zeros_like(w)
            if ax in pl.direction:
                Kset = pl.K_set_x if ax == "x" else pl.K_set_y
                K = float(F[:, i].mean() / d[:, i].mean())
                entry[f"K_meas_{ax}"] = K
                entry[f"err_{ax}_pct"] = 100.0 * (K - Kset) / Kset
                if wr.any():
                    Kr = float(F[:, i].mean() / (res.pos[w, i].mean() - res.pos[wr, i].mean()))
                    entry[f"K_rest_{ax}"], entry[f"err_rest_{ax}_pct"] = Kr, 100.0 * (Kr - Kset) / Kset
                else:
                    entry[f"K_rest_{ax}"] = entry[f"err_rest_{ax}_pct"] = None
            else:
                entry[f"K_meas_{ax}"] = entry[f"err_{ax}_pct"] = None
                entry[f"K_rest_{ax}"] = entry[f"err_rest_{ax}_pct"] = None
        out.append(entry)
    return out


# --------------------------------------------------------------------------- the comparison

def _bits(v):
    """A structure with every float replaced by its exact bit pattern (NaN-safe, -0.0 distinct)."""
    if isinstance(v, dict):
        return {k: _bits(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_bits(x) for x in v]
    if isinstance(v, (float, np.floating)):
        return ("f", np.float64(v).tobytes())
    return v


def _same(new, old):
    assert _bits(new) == _bits(old)


PLANTS = [{}, {"M": 1.7, "F_c1": 9.0, "F_v2": 70.0, "h": 90.0, "V0_p1": 9e-6, "V0_n2": 3e-6},
          {"M": 2.3, "F_c2": 21.0, "F_v1": 30.0, "h": 8.0, "V0_n1": 2.6e-6, "V0_p2": 9.5e-6}]


@pytest.fixture(scope="module")
def monte_carlo_runs(lib):
    """The Monte Carlo sweep's scenario (disturbance, 60 s) for each controller with a drawn plant."""
    sc = scenario.load("disturbance")
    runs = []
    for c, plant in zip(controller_table.NAMES, PLANTS, strict=False):
        p_plant = _params.pack({**sc.params, **plant})
        runs.append(sim.simulate(lib, sc, c, progress=False, p_plant=p_plant))
    return runs


def test_stiffness_same_as_masks(monte_carlo_runs):
    for res in monte_carlo_runs:
        new, old = metrics.stiffness(res), ref_stiffness(res)
        assert len(old) == len(res.inputs.plateaus) > 0
        _same(new, old)


def test_plateau_transients_same_as_masks(lib, monte_carlo_runs):
    for res in monte_carlo_runs:
        new, old = transients.plateaus(lib, res), ref_plateaus(lib, res)
        assert len(old) > 0 and any(e["settling_time_s"] is not None for e in old)
        _same(new, old)


def test_expected_cartesian_rows_of_the_whole_run(lib, monte_carlo_runs):
    res = monte_carlo_runs[0]
    y_old, c_old = ref_expected_positions(lib, res)
    y_new, c_new = metrics.expected_positions(lib, res)
    assert np.array_equal(y_new, y_old) and np.array_equal(c_new, c_old)
    for pl in res.inputs.plateaus:
        w = transients.window(res.t, pl.t_start, pl.t_end)
        assert np.array_equal(metrics.expected_cartesian(res, w), c_old[w])


def test_reference_steps_same_as_masks(lib, monte_carlo_runs):
    sc = scenario.load("tracking", ["duration=14.0"])
    runs = [sim.simulate(lib, sc, c, progress=False) for c in ("backstepping", "impedance")]
    for res in runs + monte_carlo_runs[:1]:
        _same(transients.reference_steps(lib, res), ref_reference_steps(lib, res))
    assert any(e["signal"] == "K_pneu1" for e in transients.reference_steps(lib, runs[0]))


def test_window_is_the_mask():
    t = np.arange(0.0, 3.0, 1e-3)
    for lo, hi in [(0.5, 1.25), (-1.0, 0.0), (0.0, 0.0005), (2.9995, 5.0), (1.0, 0.5), (0.1234, 0.1234), (4.0, 5.0)]:
        for closed, mask in (("left", (t >= lo) & (t < hi)), ("right", (t > lo) & (t <= hi))):
            w = transients.window(t, lo, hi, closed)
            assert np.array_equal(np.arange(t.size)[w], np.flatnonzero(mask)), (lo, hi, closed)
