"""The static-equilibrium model of Table 4 (birthsim.statics) against the controllers and the simulation."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from birthsim import metrics, scenario, sim, statics
from birthsim_models import layout as L
from birthsim_models import params
from conftest import assert_close

REF_POS = (0.350, -0.005)         # section 7.2's constant reference (scenarios/disturbance.toml)
K_PNEUD = (6000.0, 3000.0)        # section 7.2's K_pneud1, K_pneud2 (N/m); no static role
SCHED = (1500.0, 1500.0, 250.0, 500.0, 0.0)     # layout sched: K_clx, K_cly, B_cl1, B_cl2, K_clxy
# Rest poses drawn within +/- 40 mm of the reference joints: the loaded poses of Table 4
# are within 31 mm (y2) and 25 mm (y1) of it at 50 N and 1500 N/m.
POSE_SPREAD_M = 0.04
# At 50 N the plateaus are 17-37 mm: the force scale of the force laws' absolute floor.
FORCE_SCALE_N = 50.0


def _rest_ref(q_d):
    """The reference vector (layout ref) of a constant reference at q_d."""
    return np.array([q_d[0], 0, 0, 0, q_d[1], 0, 0, 0, K_PNEUD[0], 0, K_PNEUD[1], 0], float)


@pytest.mark.parametrize("controller", sim.CONTROLLERS)
def test_static_law_is_the_compiled_controller_at_rest(lib, rng, controller):
    """StaticLaw.f_pneu(q) equals what the compiled controller asks of F_pneu - F_pext at rest.

    Full-model backstepping: F* of ``full_virtual_controls`` at rest, the Cartesian spring
    J^T K_cart (p - p_d) with G(q) compensated.  Backstepping: F*_pneu2, F*_pneu1 of
    ``virtual_controls`` with v = 0, constant
    reference, sgn = 0 (tanh(0)) and the gains of eq. (63) at the reference; this pins
    the joint-1 spring K_cl1 m1(q) / m1(q_d) and the dropped G2 of eq. (18).  Impedance:
    the force reference F_d = F_pneu - e_F of ``impedance`` (z[2], z[6]); this pins
    eq. (67) at the measured position and the compensated G(q).  Both are the same
    arithmetic by two compiled paths: 1e-9 of the 50 N force scale (observed below 1e-13 N).
    """
    p = params.defaults()
    q_d = lib.ikm(pos=REF_POS)
    law = statics.StaticLaw(lib, controller, q_d, np.array(SCHED[:2]), np.array(SCHED[2:4]), p, p)
    g = lib.gain_tuning(q=q_d, K_cart=SCHED[:2], B_cl=SCHED[2:4])
    C = np.array([g.C1, g.C2, g.C5, g.C6])
    ref = _rest_ref(q_d)
    for _ in range(20):
        q = q_d + rng.uniform(-POSE_SPREAD_M, POSE_SPREAD_M, 2)
        P = rng.uniform(1.5e5, 6e5, 4)
        F = lib.f_pneu(P=P)
        K = lib.k_pneu(q=q, P=P)
        if controller == "backstepping":
            X = np.array([q[1], 0.0, F.F_pneu[1], K[1], q[0], 0.0, F.F_pneu[0], K[0]])
            vc = lib.virtual_controls(X=X, ref=ref, C=C, sgn=np.zeros(2))
            asked = np.array([vc.F1s, vc.F2s]) - F.F_pext
        elif controller == "backstepping_full":
            Kf = lib.k_pneu_full(q=q, P=P)
            X = np.r_[q, 0.0, 0.0, F.F_pneu, Kf]                     # layout cmf_state
            asked = lib.full_virtual_controls(X=X, ref=ref, sched=SCHED, sgn=np.zeros(2),
                                              F_hat=np.zeros(2)).F_star - F.F_pext
        else:
            z = lib.impedance(meas=np.r_[q, 0.0, 0.0, P], ref=ref, sched=SCHED, xi=np.zeros(L.XI.size)).z
            asked = F.F_pneu - np.array([z[6], z[2]]) - F.F_pext
        assert_close(law.f_pneu(q), asked, rtol=1e-9, scale=FORCE_SCALE_N, what=f"{controller} at q = {q}")


def test_eq67_has_no_off_diagonal_terms_for_equal_cartesian_stiffnesses(lib, sampler):
    """J^T diag(K, K) J is diagonal: dpos/dy1 is tangential, dpos/dy2 radial (eq. 65).

    So for K_clx = K_cly the non-diagonal joint stiffness the paper names (section 7.2)
    is zero and cannot explain the diagonal plateaus.  The two columns of J are orthogonal
    up to rounding: 1e-12 of |J_1| |J_2|.
    """
    for _ in range(50):
        J = lib.jacobian(q=sampler.q())
        off = J[:, 0] @ J[:, 1]
        assert abs(off) <= 1e-12 * np.linalg.norm(J[:, 0]) * np.linalg.norm(J[:, 1]), (J, off)


@pytest.fixture(scope="module")
def three_periods(lib):
    """Periods 1-3 of the disturbance scenario (K_cl 1500, 2250, 3000; the first dampings)
    at 10, 25 and 50 N, both controllers: 6 runs of 30 s."""
    out = {}
    for F in (10.0, 25.0, 50.0):
        sc = scenario.load("disturbance", ["duration=30", f"force.F_x={-F}", f"force.F_y={F}"])
        for c in sim.CONTROLLERS:
            out[F, c] = (sc, sim.simulate(lib, sc, c, progress=False))
    return out


# The model is exact at rest; the simulated window (the last second of a 3 s plateau,
# 1.8 s after the force ramp) still holds the tail of the slowest closed-loop mode
# (C6 = 3.3 1/s at 1500 N/m: e^(-1.8 * 3.3) = 0.3 % of the step at the window start) and
# the force loops' residual.  Largest difference measured: 0.14 point (impedance, 10 N,
# 1500 N/m, diagonal x).  0.3 point is that with a factor 2 margin, and 8 to 30 times
# smaller than the diagonal y errors the model explains at 25 and 50 N (-2.4 to -9.8 %).
PLATEAU_TOL_PCT = 0.3


@pytest.mark.parametrize("force", [10.0, 25.0, 50.0])
@pytest.mark.parametrize("controller", sim.CONTROLLERS)
def test_static_model_predicts_every_plateau(lib, three_periods, controller, force):
    sc, res = three_periods[force, controller]
    measured = metrics.stiffness(res)
    predicted = statics.scenario_plateaus(lib, sc, controller)
    assert [m["direction"] for m in measured] == [p["direction"] for p in predicted] == ["y", "xy", "x"] * 3
    for m, p in zip(measured, predicted, strict=True):
        assert m["settled"], m
        assert (m["K_set_x"], m["K_set_y"]) == (p["K_set_x"], p["K_set_y"])
        for ax in "xy":
            key = f"err_{ax}_pct"
            if ax not in m["direction"]:
                assert m[key] is None and p[key] is None
                continue
            assert abs(m[key] - p[key]) <= PLATEAU_TOL_PCT, (
                f"{controller}, {force:g} N, K_set {m['K_set_x']:g} N/m, {m['direction']} plateau, {ax} axis: "
                f"simulated E = {m[key]:.3f} %, static model {p[key]:.3f} %")


def test_diagonal_plateau_mechanism(lib):
    """What docs/findings.md says of the diagonal plateau at 50 N, 1500 N/m, from the model.

    - backstepping: the joint-1 spring at the loaded pose is K_cl1 m1(q) / m1(q_d), which
      follows eq. (67) at the loaded pose to within 1 % (the 1/r2^2 effect cancelled);
    - impedance: eq. (67) at the loaded pose, exactly;
    - eq. (67) held at the reference (the earlier impedance design) is 15-20 % stiffer
      than eq. (67) at the loaded pose, and turns the diagonal E_y positive.
    """
    K, F = (1500.0, 1500.0), (-50.0, 50.0)
    eq = {c: statics.equilibrium(lib, c, REF_POS, F, K) for c in statics.CONTROLLERS}
    at_loaded = lambda e: lib.gain_tuning(q=e.q, K_cart=K, B_cl=SCHED[2:4]).K_cl1
    assert abs(eq["backstepping"].K_joint[0] / at_loaded(eq["backstepping"]) - 1) < 0.01
    assert eq["impedance"].K_joint[0] == pytest.approx(at_loaded(eq["impedance"]), rel=1e-12)
    assert 1.15 < eq["impedance_at_reference"].K_joint[0] / at_loaded(eq["impedance_at_reference"]) < 1.20
    assert eq["impedance_at_reference"].err_pct(1) > 0 > eq["impedance"].err_pct(1)
    assert eq["backstepping"].err_pct(1) < 0
    # the uncompensated weight on cylinder 2 (G2 = -M g cos theta1, dropped by eq. 18)
    # changes sign as the arm turns past the vertical
    assert eq["backstepping"].G_uncomp[1] > 0 > statics.equilibrium(lib, "backstepping", REF_POS, (0, 0), K).G_uncomp[1]


def test_statics_needs_no_casadi():
    script = ("import sys; sys.modules['casadi'] = None\n"
              "import birthsim\nfrom birthsim import statics\nlib = birthsim.load()\n"
              "e = statics.equilibrium(lib, 'backstepping', (0.35, -0.005), (-50, 50), (1500, 1500))\n"
              "assert 'casadi' not in [m for m, v in sys.modules.items() if v is not None]\n"
              "print(round(e.err_pct(1), 1))\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert float(out.stdout) < 0
