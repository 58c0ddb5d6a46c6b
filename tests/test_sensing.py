"""Rig sensing in C (generated/birthsim_sense.c): sensor models, estimators, the simulator's rig mode.

What is checked against what:

- the sensor chain against its definition (docs/NOTES.md section 3): quantization, offsets,
  noise, clipping, the tracker's rate, latency and noise, the spool's first-order lag;
- the datasheet models against a NumPy reference of the same equations, fed what the C state
  drew: the tracker's static-accuracy field (its RMS over the box, its smoothness, a function
  of the position only, seeded) and the pressure sensors' span error, nonlinearity and
  hysteresis (visible after the vented tare, which removes the offset only);
- the alpha-beta estimator against its design (double pole of the error dynamics at r),
  and latency compensation on a ramp;
- the Kalman estimator's model (generated est_accel) against the plant's acceleration and
  its Jacobians against central differences; the replay that compensates the latency;
- the simulator's ideal mode against the exact state, rig mode for bit-reproducibility,
  and the claim of docs/findings.md that the Kalman estimator removes the stiffness bias
  the alpha-beta estimator leaves.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from birthsim import metrics, scenario, sensing, sim
from birthsim.errors import ScenarioError
from birthsim.sensing import EstimatorSettings, PressureSensor, SensingError, Tracker
from birthsim_models import layout as L
from birthsim_models import params

from conftest import FD_STEP

P_DEF = params.defaults()
P_ATM = float(P_DEF[params.INDEX["P_atm"]])


def _state(lib, q=(0.0, 0.0), P=P_ATM):
    x = np.zeros(L.STATE.size)
    x[L.STATE["q"]] = q
    x[L.STATE["P"]] = P
    x[L.STATE["T"]] = 298.0
    return x


def _cfg(**estimator):
    return sensing.pack(PressureSensor(), Tracker(), EstimatorSettings(**estimator))


def _short(sets=(), duration=2.0):
    return scenario.load("disturbance", [f"duration={duration}", *sets])


# --------------------------------------------------------------------------- the sensor chain
def test_pressure_chain_offset_noise_quantization_and_clipping(lib):
    ps = PressureSensor(span_error=0.0, nonlinearity=0.0, hysteresis=0.0)       # the offset alone (the rest below)
    cfg = sensing.pack(ps, Tracker(), EstimatorSettings())
    x = _state(lib, P=np.array([1.0e5, 3.0e5, 5.0e5, 7.0e5]))
    rig = sensing.RigSensors(lib, cfg, 7, P_DEF.copy(), x)
    reads = []
    for _ in range(4000):
        rig.read()
        reads.append(rig.volts.copy())
    V = np.array(reads)
    np.testing.assert_allclose(V / ps.lsb_v, np.round(V / ps.lsb_v), atol=1e-6)      # on the ADC's grid
    line = ps.volts(x[L.STATE["P"]], P_ATM)
    offset = V.mean(0) - line
    assert np.all(np.abs(offset) <= ps.accuracy * ps.v_span + 4 * ps.noise_v_rms / math.sqrt(len(V)))
    assert np.ptp(offset) > 0                                             # one offset per sensor
    np.testing.assert_allclose(V.std(0), math.hypot(ps.noise_v_rms, ps.lsb_v / math.sqrt(12)), rtol=0.06)
    x[L.STATE["P"]] = [50e5, 0.0, 1e5, 1e5]                              # beyond the output's range
    rig.read()
    assert rig.volts[0] == pytest.approx(ps.v_sat_hi, abs=ps.lsb_v) and rig.volts[1] == pytest.approx(
        ps.v_sat_lo, abs=ps.lsb_v)


def test_tracker_rate_latency_noise_and_age(lib):
    tr = Tracker()
    cfg = _cfg()
    x = _state(lib)
    p = P_DEF.copy()
    rig = sensing.RigSensors(lib, cfg, 3, p, x)
    rig.U[:] = sensing.U_CLOSED
    seqs, ages, poses, truth = [], [], [], []
    for _ in range(2000):                                   # 2 s of 1 ms rig ticks, valves closed
        assert rig.tick(10, 1e-4) == 0
        seqs.append(rig.seq)
        ages.append(rig.age)
        poses.append(rig.pose.copy())
        truth.append(np.asarray(lib.fkm(q=x[L.STATE["q"]], p=p), float))
    seqs = np.array(seqs)
    assert seqs[-1] == pytest.approx(2.0 * tr.rate_hz, abs=1)          # 80 samples a second
    new = np.flatnonzero(np.diff(seqs)) + 1
    # a sample is delivered latency after it was taken (on the first tick at or after each instant)
    assert np.all(np.array(ages)[new] >= tr.latency - 1e-9) and np.all(np.array(ages)[new] <= tr.latency + 1e-3 + 1e-9)
    assert max(ages) <= tr.latency + 1.0 / tr.rate_hz + 1e-3 + 1e-9
    lag = int(round(tr.latency / 1e-3))                                # the pose when it was taken
    taken = np.array(truth)[new - lag]
    noise = np.array(poses)[new] - taken - rig.field(taken)             # less the static-accuracy error there
    np.testing.assert_allclose(noise.std(0), tr.noise_rms, rtol=0.2)   # the resolution, per sample
    assert np.all(np.abs(noise.mean(0)) < 4 * tr.noise_rms / math.sqrt(len(noise)))


# --------------------------------------------------------------------------- the datasheet models
def _box_grid(tr, n):
    gx, gy = np.meshgrid(np.linspace(tr.box_x_lo, tr.box_x_hi, n), np.linspace(tr.box_y_lo, tr.box_y_hi, n))
    return np.stack([gx.ravel(), gy.ravel()], 1)


def _field_reference(draws, pos):
    """The field of birthsim_sense.c in NumPy: A_a (sum_k cos(w_ak . pos + phi_ak) - m_a)."""
    T = draws["terms"]
    out = np.zeros((len(pos), 2))
    for a in range(2):
        raw = np.cos(pos @ T[a, :, :2].T + T[a, :, 2]).sum(1)
        out[:, a] = draws["amp"][a] * (raw - draws["mean"][a])
    return out


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_tracker_field_has_the_static_accuracy_over_the_box(lib, seed):
    tr = Tracker()
    rig = sensing.RigSensors(lib, _cfg(), seed, P_DEF.copy(), _state(lib))
    e = rig.field(_box_grid(tr, 101))                      # finer than the C's 41 x 41 scaling grid
    # RMS per axis 1.4 mm within 3 % (the two grids' quadratures differ), mean removed (registration)
    np.testing.assert_allclose(np.sqrt(np.mean(e ** 2, 0)), tr.accuracy_rms, rtol=0.03)
    assert np.all(np.abs(e.mean(0)) < 0.1 * tr.accuracy_rms)


def test_tracker_field_against_a_numpy_reference(lib, rng):
    tr = Tracker()
    rig = sensing.RigSensors(lib, _cfg(), 4, P_DEF.copy(), _state(lib))
    d = rig.draws()
    assert d["terms"].shape == (2, tr.accuracy_terms, 3)
    # the scaling: mean and RMS over the C's grid of the box, from the drawn terms alone
    n = 41
    grid = _box_grid(tr, n)
    for a in range(2):
        raw = np.cos(grid @ d["terms"][a, :, :2].T + d["terms"][a, :, 2]).sum(1)
        assert d["mean"][a] == pytest.approx(raw.mean(), rel=1e-10, abs=1e-12)
        assert d["amp"][a] == pytest.approx(tr.accuracy_rms / raw.std(), rel=1e-9)
    pos = np.c_[rng.uniform(0.2, 0.5, 200), rng.uniform(-0.1, 0.08, 200)]     # inside and around the box
    np.testing.assert_allclose(rig.field(pos), _field_reference(d, pos), rtol=1e-11, atol=1e-15)
    # the spectrum: w ~ N(0, I / L^2) (64 draws per axis: the sample RMS of w L within 35 % of 1)
    wl = d["terms"][:, :, :2].ravel() * tr.accuracy_length
    assert 0.65 < np.sqrt(np.mean(wl ** 2)) < 1.35


def test_tracker_field_is_smooth_on_its_correlation_length(lib):
    """Finite differences of the field are bounded by accuracy_rms / accuracy_length (a slope,
    not a noise): for the kernel exp(-r^2 / 2 L^2) the slope's RMS per direction is sigma / L;
    the scaling over a box about 2 L wide raises it.  A white noise of the same RMS over the
    same 0.1 mm steps would read slopes of 14 m/m."""
    tr = Tracker()
    bound = tr.accuracy_rms / tr.accuracy_length
    pts = _box_grid(tr, 41)
    for seed in (1, 2, 3):
        rig = sensing.RigSensors(lib, _cfg(), seed, P_DEF.copy(), _state(lib))
        slopes = []
        for h in (1e-4, 5e-5):
            e0 = rig.field(pts)
            slopes.append(np.stack([(rig.field(pts + [h, 0.0]) - e0) / h, (rig.field(pts + [0.0, h]) - e0) / h]))
        # differentiable: the one-sided difference converges as h halves (error O(h |e''|), |e''| ~ sigma / L^2)
        assert np.abs(slopes[0] - slopes[1]).max() < 10 * bound * 1e-4 / tr.accuracy_length
        rms = np.sqrt(np.mean(slopes[0] ** 2, axis=1))                     # per direction and axis
        assert np.all(rms < 6 * bound) and np.all(rms > 0.2 * bound)
        assert np.abs(slopes[0]).max() < 20 * bound
    # halving the correlation length steepens it (the same draws, scaled: w ~ N(0, I / L^2))
    short = sensing.pack(PressureSensor(), Tracker(accuracy_length=tr.accuracy_length / 2), EstimatorSettings())
    r_long = sensing.RigSensors(lib, _cfg(), 1, P_DEF.copy(), _state(lib))
    r_short = sensing.RigSensors(lib, short, 1, P_DEF.copy(), _state(lib))
    np.testing.assert_allclose(r_short.draws()["terms"][:, :, :2], 2 * r_long.draws()["terms"][:, :, :2], rtol=1e-14)


def test_tracker_field_is_a_function_of_position_and_seed(lib):
    still = sensing.pack(PressureSensor(), Tracker(noise_rms=0.0, latency=0.0), EstimatorSettings())
    x = _state(lib, q=(0.01, -0.02))
    p = P_DEF.copy()
    rig = sensing.RigSensors(lib, still, 9, p, x)
    rig.U[:] = sensing.U_CLOSED
    errs, seq = [], rig.seq
    for _ in range(300):                                   # 0.3 s, valves closed: the robot barely moves
        assert rig.tick(10, 1e-4) == 0
        if rig.seq != seq:                                 # a sample taken (and, latency 0, delivered) now
            seq = rig.seq
            truth = np.asarray(lib.fkm(q=x[L.STATE["q"]], p=p), float)
            np.testing.assert_allclose(rig.pose - truth, rig.field(truth), rtol=0, atol=1e-12)
            errs.append(rig.pose - truth)
    errs = np.array(errs)
    assert len(errs) >= 20 and np.hypot(*errs[0]) > 1e-5
    assert np.ptp(errs, axis=0).max() < 0.05 * Tracker().accuracy_rms      # still pose: a bias, not noise
    same = sensing.RigSensors(lib, still, 9, p, x)
    other = sensing.RigSensors(lib, still, 10, p, x)
    for k in ("terms", "amp", "mean", "offset", "span_error", "nonlinearity", "hysteresis"):
        np.testing.assert_array_equal(same.draws()[k], rig.draws()[k])
    assert not np.array_equal(other.draws()["terms"], rig.draws()["terms"])
    # the field has a generator of its own: the noise's and the pressure sensors' draws do not move with it
    more = sensing.pack(PressureSensor(), Tracker(noise_rms=0.0, accuracy_terms=8), EstimatorSettings())
    fewer = sensing.RigSensors(lib, more, 9, p, x)
    np.testing.assert_array_equal(fewer.draws()["offset"], rig.draws()["offset"])
    np.testing.assert_array_equal(fewer.draws()["terms"][0, :8], rig.draws()["terms"][0, :8])   # x's come first


def _pressure_reference(d, ps, u_seq, hw):
    """The pressure line of birthsim_sense.c in NumPy, noise-free: volts per reading of u_seq (n, 4)."""
    z = np.zeros(4)
    out, last = [], None
    for u in u_seq:
        if last is not None:
            du = u - last
            sg = np.where(du > 0, 1.0, -1.0)
            z = np.where(du != 0, sg + (z - sg) * np.exp(-np.abs(du) / hw), z)
        last = u
        out.append(ps.v_zero + ps.v_span * (u * (1 + d["span_error"]) + d["nonlinearity"] * (6 * u * u - 6 * u + 1)
                                            - d["hysteresis"] * z * 4 * u * (1 - u)) + d["offset"])
    return np.array(out)


def _pa(lib, est, cfg, volts):
    P = np.zeros(4)
    D = sensing.ctypes.POINTER(sensing.ctypes.c_double)
    lib.driver.cdll.birthsim_pressure_pa(est.state.ctypes.data_as(sensing.ctypes.c_void_p), cfg.ctypes.data_as(D),
                                         sensing.ctypes.c_double(P_ATM), volts.ctypes.data_as(D), P.ctypes.data_as(D))
    return P


def test_pressure_span_nonlinearity_hysteresis_survive_the_tare(lib):
    ps = PressureSensor(noise_v_rms=0.0, adc_bits=24)
    cfg = sensing.pack(ps, Tracker(), EstimatorSettings())
    p = P_DEF.copy()
    x = _state(lib)
    rig = sensing.RigSensors(lib, cfg, 5, p, x)
    est = sensing.CEstimator(lib, cfg, p)
    d = rig.draws()
    assert np.all(np.abs(d["span_error"]) <= ps.span_error) and np.ptp(d["span_error"]) > 0
    assert np.all(np.abs(d["nonlinearity"]) <= ps.nonlinearity) and np.ptp(d["nonlinearity"]) > 0
    assert np.all((d["hysteresis"] >= 0) & (d["hysteresis"] <= ps.hysteresis)) and np.ptp(d["hysteresis"]) > 0
    sensing.tare(rig, est, 10)
    # a cycle: vented -> 6 bar gauge -> vented -> 3 bar, readings as the compiled chain gives them
    gauge = np.r_[np.linspace(0, 6e5, 61), np.linspace(6e5, 0, 61)[1:], np.linspace(0, 3e5, 31)[1:]]
    volts, errs = [], []
    for g in gauge:
        x[L.STATE["P"]] = P_ATM + g
        rig.read()
        volts.append(rig.volts.copy())
        errs.append(_pa(lib, est, cfg, rig.volts) - x[L.STATE["P"]])
    volts, errs = np.array(volts), np.array(errs)
    u = np.repeat(gauge[:, None], 4, 1) / ps.span_pa
    ref = _pressure_reference(d, ps, np.r_[np.zeros((1, 4)), u], ps.hysteresis_width)[1:]   # the tare's reading first
    np.testing.assert_allclose(volts, ref, rtol=0, atol=ps.lsb_v)                              # compiled vs NumPy
    # the tare took out the offset (and the bow at zero): vented reads true to the ADC's step
    pa_lsb = ps.lsb_v * ps.span_pa / ps.v_span
    assert np.abs(errs[0]).max() < 2 * pa_lsb
    # what it cannot take out: at 6 bar gauge the span error and the bow, well above the ADC's step
    top = np.argmax(gauge)
    u6 = gauge[top] / ps.span_pa
    expect = ps.span_pa * (d["span_error"] * u6 + d["nonlinearity"] * 6 * (u6 * u6 - u6)
                           - d["hysteresis"] * 4 * u6 * (1 - u6) * 1.0)
    np.testing.assert_allclose(errs[top], expect, rtol=0.02, atol=3 * pa_lsb)
    assert np.abs(errs[top]).max() > 100 * pa_lsb
    # hysteresis: the same 3 bar reads higher falling than rising, by about 2 h H(u) (z saturated at +-1)
    g3 = 3e5
    up, down = np.flatnonzero(gauge == g3)[0], np.flatnonzero(gauge == g3)[1]
    u3 = g3 / ps.span_pa
    gap = (errs[down] - errs[up]) / (ps.span_pa * 4 * u3 * (1 - u3))
    z_up = 1 - np.exp(-u3 / ps.hysteresis_width)
    z_dn = 1 - np.exp(-(6e5 - g3) / ps.span_pa / ps.hysteresis_width)
    np.testing.assert_allclose(gap, d["hysteresis"] * (z_up + z_dn), rtol=0.02, atol=3 * pa_lsb / ps.span_pa)
    assert np.all(errs[down] >= errs[up] - 2 * pa_lsb) and np.max(errs[down] - errs[up]) > 50 * pa_lsb


def test_spool_lag_is_an_exact_first_order_response(lib):
    cfg = _cfg()
    p = P_DEF.copy()
    tau = float(p[params.INDEX["tau_valve"]])
    rig = sensing.RigSensors(lib, cfg, 0, p, _state(lib))
    rig.U[:] = [7.0, 3.0, 5.0, 6.0]
    dt = 1e-3
    spool = np.full(4, sensing.U_CLOSED)
    for _ in range(5):
        rig.tick(10, dt / 10)
        a = math.exp(-dt / tau)
        mean = rig.U + (spool - rig.U) * (tau / dt) * (1 - a)
        np.testing.assert_allclose(rig.U_applied, mean, rtol=1e-13)
        spool = rig.U + (spool - rig.U) * a
    cfg_off = sensing.pack(PressureSensor(), Tracker(), EstimatorSettings(), spool=False)
    rig = sensing.RigSensors(lib, cfg_off, 0, p, _state(lib))
    rig.U[:] = [7.0, 3.0, 5.0, 6.0]
    rig.tick(10, 1e-4)
    np.testing.assert_array_equal(rig.U_applied, rig.U)


def test_tare_removes_the_pressure_offsets(lib):
    """Offsets only (span error, nonlinearity, hysteresis off): the tare leaves the noise alone.
    With them on, test_pressure_span_nonlinearity_hysteresis_survive_the_tare."""
    ps = PressureSensor(span_error=0.0, nonlinearity=0.0, hysteresis=0.0)
    cfg = sensing.pack(ps, Tracker(), EstimatorSettings())
    p = P_DEF.copy()
    x = _state(lib)
    rig = sensing.RigSensors(lib, cfg, 11, p, x)
    est = sensing.CEstimator(lib, cfg, p)

    def mean_error(n=2000):
        err = np.zeros(4)
        P = np.zeros(4)
        for _ in range(n):
            rig.read()
            lib.driver.cdll.birthsim_pressure_pa(est.state.ctypes.data_as(sensing.ctypes.c_void_p),
                                                 cfg.ctypes.data_as(sensing.ctypes.POINTER(sensing.ctypes.c_double)),
                                                 sensing.ctypes.c_double(P_ATM),
                                                 rig.volts.ctypes.data_as(sensing.ctypes.POINTER(sensing.ctypes.c_double)),
                                                 P.ctypes.data_as(sensing.ctypes.POINTER(sensing.ctypes.c_double)))
            err += P - x[L.STATE["P"]]
        return err / n

    before = mean_error()
    pa_per_v = ps.span_pa / ps.v_span
    assert np.abs(before).max() > 20 * ps.noise_v_rms * pa_per_v / math.sqrt(2000)     # offsets are visible
    sensing.tare(rig, est, 500)
    x[L.STATE["P"]] = [3e5, 2e5, 4e5, 1.5e5]               # the offsets are independent of the pressure
    after = mean_error()
    assert np.abs(after).max() < 5 * ps.noise_v_rms * pa_per_v / math.sqrt(500)


# --------------------------------------------------------------------------- the estimators
def _poses(lib, q):
    return lib.fkm.batch(q=q, p=P_DEF)


def test_alpha_beta_error_dynamics_have_a_double_pole(lib):
    bw, T = 12.0, 1 / 80
    est = sensing.CEstimator(lib, _cfg(kind="alpha_beta", bandwidth_hz=bw), P_DEF.copy())
    q0, q1 = np.array([0.0, 0.0]), np.array([0.004, -0.003])
    P = np.full(4, P_ATM)
    e = []
    for k in range(30):
        q = q0 if k == 0 else q1
        assert est.step(k * T, P, _poses(lib, q[None])[0], k * T, k)
        e.append(q1 - L.MEAS.take(est.meas, "q"))
    e = np.array(e)[1:]
    r = math.exp(-2 * math.pi * bw * T)
    # (z - r)^2: e_{k+2} - 2 r e_{k+1} + r^2 e_k = 0 once the step has entered
    resid = e[2:] - 2 * r * e[1:-1] + r * r * e[:-2]
    assert np.abs(resid).max() < 1e-9 * np.abs(e).max() + 1e-13
    assert np.abs(e[-1]).max() < 1e-3 * np.abs(e[0]).max()


def test_alpha_beta_compensates_the_latency_on_a_ramp(lib):
    est = sensing.CEstimator(lib, _cfg(kind="alpha_beta"), P_DEF.copy())
    v, lat, P = np.array([0.02, -0.01]), 5e-3, np.full(4, P_ATM)
    for j in range(300):
        t_m = j / 80
        now = t_m + lat
        est.step(now, P, _poses(lib, (v * t_m)[None])[0], t_m, j)
    np.testing.assert_allclose(L.MEAS.take(est.meas, "qdot"), v, rtol=1e-6)
    np.testing.assert_allclose(L.MEAS.take(est.meas, "q"), v * now, atol=1e-8)


def test_alpha_beta_velocity_noise_falls_with_bandwidth(lib, rng):
    out = {}
    P = np.full(4, P_ATM)
    noise = rng.normal(0, 1.4e-3, (3000, 2))
    pose0 = _poses(lib, np.zeros((1, 2)))[0]
    for bw in (6.0, 24.0):
        est = sensing.CEstimator(lib, _cfg(kind="alpha_beta", bandwidth_hz=bw), P_DEF.copy())
        vs = []
        for j in range(3000):
            est.step(j / 80, P, pose0 + noise[j], j / 80, j)
            if j > 200:
                vs.append(L.MEAS.take(est.meas, "qdot").copy())
        out[bw] = np.std(vs)
    assert out[6.0] < out[24.0] / 2


def test_est_accel_is_the_plant_acceleration_without_the_force(lib, sampler, rng):
    p = P_DEF.copy()
    v_sgn = float(p[params.INDEX["v_sgn"]])
    for _ in range(20):
        q, qd = sampler.q(), sampler.qdot()
        x = np.zeros(L.STATE.size)
        x[L.STATE["q"]], x[L.STATE["qdot"]] = q, qd
        x[L.STATE["P"]], x[L.STATE["T"]] = rng.uniform(1.5e5, 6e5, 4), 298.0
        P = x[L.STATE["P"]]
        xdot = lib.plant_rhs_flows(x=x, q_m=np.zeros(4), F_cart=np.zeros(2), p=p)
        a = lib.est_accel(q=q, qdot=qd, P=P, v_sgn=v_sgn, p=p)
        np.testing.assert_allclose(a.a, L.STATE.take(np.asarray(xdot, float), "qdot"), rtol=1e-9, atol=1e-9)
        # the Jacobians the filter's prediction uses, against central differences
        for name, arg, base in (("A_v", "qdot", qd), ("A_q", "q", q)):
            J = np.zeros((2, 2))
            for j in range(2):
                h = FD_STEP * max(1.0, abs(base[j]))
                kw = {"q": q, "qdot": qd}
                hi, lo = base.copy(), base.copy()
                hi[j] += h
                lo[j] -= h
                f = [np.asarray(lib.est_accel(**{**kw, arg: b}, P=P, v_sgn=v_sgn, p=p).a, float) for b in (hi, lo)]
                J[:, j] = (f[0] - f[1]) / (2 * h)
            np.testing.assert_allclose(getattr(a, name), J, rtol=1e-5, atol=1e-4 * np.abs(J).max())


@pytest.fixture(scope="module")
def ideal_run(lib):
    """The tracking scenario (7.1, no external force), exact sensing: the truth the estimators are fed."""
    return sim.simulate(lib, scenario.load("tracking", ["duration=8"]), "backstepping", progress=False)


def _offline(lib, r, latency, noise=0.0, kind="kalman", seed=0):
    """The estimator fed an ideal run's pressures and poses at 80 Hz, delivered ``latency`` late."""
    est = sensing.CEstimator(lib, _cfg(kind=kind), r.scenario.p_ctl())
    rs = np.random.default_rng(seed)
    P, pos = r.state("P"), r.pos
    out, pend, seq, pend_times = np.zeros((r.n, 4)), [], 0, []
    for k in range(r.n):
        t = r.t[k]
        if k == math.ceil(len(pend_times) * 12.5 - 1e-9):          # 80 Hz: the first tick at or after j / 80 s
            pend_times.append(t)
            pend.append((t, pos[k] + rs.normal(0, noise, 2)))
        sample = None
        while pend and pend[0][0] + latency <= t + 1e-9:
            sample = pend.pop(0)
            seq += 1
        est.step(t, P[k], *(sample[::-1] + (seq,) if sample else ()))
        out[k] = est.meas[:4]
    keep = r.t > 1.0
    truth = np.c_[r.state("q"), r.state("qdot")]
    return np.sqrt(np.mean((out[keep] - truth[keep]) ** 2, axis=0))


def test_kalman_replay_compensates_the_tracker_latency(lib, ideal_run):
    e0 = _offline(lib, ideal_run, 0.0)
    e10 = _offline(lib, ideal_run, 10e-3)
    assert np.all(e10 < 2 * e0 + [2e-5, 2e-5, 2e-4, 2e-4])  # latency costs little: positions (m), velocities (m/s)
    assert np.all(e10[:2] < 1e-4)                            # a tenth of a millimetre without tracker noise


def test_kalman_velocity_is_far_less_noisy_than_alpha_betas(lib, ideal_run):
    res = Tracker().noise_rms                              # the tracker's per-sample noise: its resolution
    kal = _offline(lib, ideal_run, 5e-3, noise=res)
    ab = _offline(lib, ideal_run, 5e-3, noise=res, kind="alpha_beta")
    assert np.all(kal[2:] < 0.75 * ab[2:])                 # in motion (7.1); at rest the gap is far wider (findings)


# --------------------------------------------------------------------------- the simulator
def test_ideal_sensing_is_the_default_and_logs_the_exact_state(lib):
    sc = _short()
    assert sc.sensors.mode == "ideal"
    r = sim.simulate(lib, sc, "impedance", progress=False)
    np.testing.assert_array_equal(L.LOG.take(r.log, "meas"), r.state(L.MEAS.names))


def test_rig_sensing_is_bit_reproducible_and_seeded(lib):
    runs = [sim.simulate(lib, _short(['sensors.mode="rig"', f"seed={s}"]), "backstepping", progress=False)
            for s in (1, 1, 2)]
    np.testing.assert_array_equal(runs[0].log, runs[1].log)
    assert not np.array_equal(runs[0].log, runs[2].log)
    m, x = L.LOG.take(runs[0].log, "meas"), runs[0].state(L.MEAS.names)
    assert not np.array_equal(m, x)                                   # the controller saw the sensors
    assert np.median(np.abs(L.MEAS.take(m, "q") - L.MEAS.take(x, "q"))) < 1.4e-3   # within the tracker's noise


@pytest.mark.parametrize("sets, needle", [
    (['sensors.mode="bogus"'], "sensors.mode"),
    (['sensors.tracker.latency=0.5'], "sensors.tracker.latency = 0.5 s"),
    (['sensors.estimator.kind="lqe"'], "sensors.estimator.kind"),
    (['sensors.tracker.rate_hz=300'], "rate_max_hz"),
    (['sensors.tracker.box_x_lo=0.5'], "sensors.tracker.box_x_lo = 0.5 m must be below sensors.tracker.box_x_hi"),
    (['sensors.tracker.accuracy_terms=65'], "sensors.tracker.accuracy_terms"),
    (['sensors.tracker.accuracy_length=0.001'], "sensors.tracker.accuracy_length"),
    (['sensors.pressure.hysteresis=0.5'], "sensors.pressure.hysteresis"),
])
def test_bad_sensing_settings_are_refused_by_name(sets, needle):
    with pytest.raises(ScenarioError) as exc:
        _short(sets)
    assert needle in str(exc.value)


def test_tare_needs_vented_chambers(lib):
    sc = _short(['sensors.mode="rig"', "initial.P=2e5"])
    with pytest.raises(ScenarioError, match=r"initial.P = 200000 Pa is not P_atm"):
        sim.simulate(lib, sc, "backstepping", progress=False)


def test_rig_sensing_needs_the_compiled_library(lib):
    import birthsim
    casadi_lib = birthsim.load(generated=False)
    with pytest.raises(ScenarioError, match="compiled library"):
        sim.simulate(casadi_lib, _short(['sensors.mode="rig"']), "backstepping", progress=False)


def test_sensing_error_is_a_setting_error():
    with pytest.raises(SensingError, match="rate_max_hz"):
        Tracker(rate_hz=300.0)


def _single_axis_errors(lib, controller, sets, seeds):
    out = []
    for s in seeds:
        r = sim.simulate(lib, scenario.load("disturbance", [*sets, f"seed={s}"]), controller, progress=False)
        out += [e[f"err_{e['direction']}_pct"] for e in metrics.stiffness(r) if e["direction"] != "xy" and e["settled"]]
    return np.array(out)


# the sensing before the datasheet models: a tracker with 1.4 mm of white noise per sample and no
# static field, pressure sensors with an offset only
WHITE_TRACKER = ['sensors.mode="rig"', "sensors.tracker.noise_rms=1.4e-3", "sensors.tracker.accuracy_rms=0",
                 "sensors.pressure.span_error=0", "sensors.pressure.nonlinearity=0", "sensors.pressure.hysteresis=0"]


def test_kalman_removes_the_stiffness_error_of_rig_sensing(lib):
    """docs/findings.md: under a tracker's white noise (1.4 mm per sample, the model before the
    datasheet ones) the alpha-beta estimator's noisy velocity spreads the rendered stiffness (with
    the force integrators' anti-windup, models/antiwindup.py, the spread no longer adds up to the
    +1.1 % mean it gave without it: backstepping, seeds 1-2, single-axis settled plateaus, mean
    -0.62 %, rms 2.82 %); the Kalman estimator keeps the mean within 1 % and the rms near 1 %
    (-0.05 %, 1.05 %), the rest being the tracker's noise."""
    ab = _single_axis_errors(lib, "backstepping", [*WHITE_TRACKER, 'sensors.estimator.kind="alpha_beta"'], (1, 2))
    kal = _single_axis_errors(lib, "backstepping", WHITE_TRACKER, (1, 2))
    rms = lambda a: float(np.sqrt(np.mean(a ** 2)))           # noqa: E731
    assert abs(kal.mean()) < 1.0
    assert rms(kal) < rms(ab) - 1.0
