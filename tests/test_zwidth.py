"""The closed loop linearized over one control period (birthsim.linearize) and the Z-width tool (birthsim.zwidth).

Derivatives against central differences of the same map, the DC gain against the requested static
compliance, stability, the export to python-control, the passivity criterion on an exact sampled
mass-spring-damper, the chirp validation against the compiled simulator (the issue's 5 % / 5 deg up
to 20 Hz at the 7.2 pose) and the command line's refusals.
"""
import types

import numpy as np
import pytest

import birthsim
from birthsim import linearize as lz, scenario, zwidth as zw
from birthsim_models import controller_table, layout as L


@pytest.fixture(scope="module")
def lib():
    lib = birthsim.load()
    assert lib.generated, "the compiled library is needed (make codegen)"
    return lib


@pytest.fixture(scope="module")
def sc():
    return scenario.load("disturbance")


@pytest.fixture(scope="module")
def lins(lib, sc):
    """Each controller linearized at the 7.2 pose (t = 0: K = 1500 N/m, B_cl = 250 / 500 N s/m, unloaded)."""
    return {c: lz.linearize(lib, lz.pose(lib, sc, c)) for c in controller_table.NAMES}


def test_equilibrium_is_a_fixed_point(lins):
    for c, lin in lins.items():
        e = lz.evaluate(lin.pose, lin.z)
        s = lz.state_scales(lin.pose.p_plant)
        assert np.max(np.abs(e["z_next"] - lin.z) / s) < 1e-8, c
        assert np.max(np.abs(lin.y[2:])) < 1e-9, c                       # at rest


@pytest.mark.parametrize("controller", controller_table.NAMES)
def test_jacobian_matches_central_differences(lins, controller):
    """A = dPhi/dz and B = dPhi/dF (CasADi) against central differences of the period map, column by column."""
    lin = lins[controller]
    ps = lin.pose
    s = lz.state_scales(ps.p_plant)
    cols = [(j, s[j] * 1e-3) for j in range(lin.z.size)]
    for j, hstep in cols:
        d = np.zeros(lin.z.size)
        d[j] = hstep
        fd = (lz.evaluate(ps, lin.z + d)["z_next"] - lz.evaluate(ps, lin.z - d)["z_next"]) / (2 * hstep)
        # compared in scaled units (each row by its state scale, the column by its step's scale)
        err = np.abs(fd - lin.A[:, j]) * s[j] / s
        ref = max(np.max(np.abs(lin.A[:, j]) * s[j] / s), 1e-12)
        assert np.max(err) / ref < 1e-4, (lin.names[j], np.max(err) / ref)
    for a in range(2):
        dF = np.zeros(2)
        dF[a] = 1e-3
        fd = (lz.evaluate(ps, lin.z, ps.F0 + dF)["z_next"] - lz.evaluate(ps, lin.z, ps.F0 - dF)["z_next"]) / 2e-3
        ref = np.max(np.abs(lin.B[:, a]) / s)
        assert np.max(np.abs(fd - lin.B[:, a]) / s) / ref < 1e-6, a


def test_dc_gain_is_the_requested_static_compliance(lib, lins):
    """The full-model controller renders K_cart: C (I - A)^-1 B = K_cart^-1 (within 1e-6 relative, Frobenius)."""
    lin = lins["backstepping_full"]
    _, _, K = lz.cartesian_request(lib, lin.pose)
    err = np.linalg.norm(lin.dc_compliance() - np.linalg.inv(K)) / np.linalg.norm(np.linalg.inv(K))
    assert err < 1e-6, err


def test_poles_inside_the_unit_circle_at_the_nominal_request(lins):
    for c, lin in lins.items():
        assert lin.spectral_radius < 1.0, (c, lin.spectral_radius)


def test_statespace_export(lins):
    import control
    lin = lins["impedance"]
    sys_ = lin.ss()
    assert isinstance(sys_, control.StateSpace) and sys_.dt == pytest.approx(lin.pose.dt)
    assert sys_.ninputs == 2 and sys_.noutputs == 4 and sys_.nstates == len(lin.names)
    assert np.allclose(control.dcgain(sys_)[:2], lin.dc_compliance(), rtol=1e-8, atol=1e-12)
    assert np.allclose(np.sort_complex(sys_.poles()), np.sort_complex(lin.poles))
    f = np.array([0.5, 5.0, 50.0])
    H = np.stack([sys_(np.exp(2j * np.pi * fk * lin.dt))[:2] for fk in f])
    assert np.allclose(H, lin.compliance(f), rtol=1e-9)


def _sampled_msd(M, B, K, dt):
    """The exact zero-order-hold discretization of M x'' + B x' + K x = F on each axis (two uncoupled axes)."""
    from scipy.linalg import expm
    Ac = np.array([[0.0, 1.0], [-K / M, -B / M]])
    Bc = np.array([[0.0], [1.0 / M]])
    E = expm(np.block([[Ac, Bc], [np.zeros((1, 3))]]) * dt)
    Ad, Bd = E[:2, :2], E[:2, 2:]
    A = np.kron(np.eye(2), Ad)
    Bm = np.kron(np.eye(2), Bd)
    C = np.kron(np.eye(2), np.array([[1.0, 0.0]]))
    return types.SimpleNamespace(dt=dt, compliance=lambda f: lz.compliance(A, Bm, C, dt, f))


def test_passivity_criterion_on_an_exact_sampled_mass_spring_damper():
    """A held force on a mass-spring-damper does work F_k (x_k+1 - x_k): passive for B >= 0, not for B < 0;
    at low frequency Re Z_p is the damping B."""
    dt = 1e-3
    f = zw.frequencies(dt, lo=0.01)
    for B in (0.0, 5.0, 200.0):
        p = zw.passivity(_sampled_msd(2.0, B, 1500.0, dt), f)
        assert p["passive"] and all(p["passive_axis"]), (B, p)
        assert p["low_frequency_damping_N_s_per_m"][0] == pytest.approx(B, abs=1e-3 * max(B, 1.0))
    p = zw.passivity(_sampled_msd(2.0, -5.0, 1500.0, dt), f)
    assert not p["passive"] and p["min_eig_N_s_per_m"] < -4.0


def test_chirp_response_matches_the_linearization(lib, lins):
    """The issue's target for one controller: within 5 % and 5 deg up to 20 Hz (the others: --validate)."""
    v = zw.validate(lib, lins["backstepping_full"])
    assert v["method_error_relative"] < 1e-6                      # the estimate itself is exact on the linear model
    assert v["bins"] > 100
    assert v["worst_magnitude_pct"] <= 100 * zw.TOL_MAG, v["axes"]
    assert v["worst_phase_deg"] <= zw.TOL_PHASE_DEG, v["axes"]
    v_sgn = float(lins["backstepping_full"].pose.p_plant[lz._params.INDEX["v_sgn"]])
    assert v["peak_piston_speed_m_per_s"] < 0.2 * v_sgn           # the small-signal regime it was designed for


def test_negative_port_damping_returns_energy_on_the_simulated_loop(lib, lins):
    """Where Re Z_p,yy < 0 (impedance controller, y, at the nominal request) a sinusoidal held push does negative
    work on the compiled simulator's loop, and positive work at a frequency where Re Z_p,yy > 0; both within 10 %
    of the linearization's mean power."""
    lin = lins["impedance"]
    p = zw.passivity(lin, zw.frequencies(lin.dt, lo=0.01))
    f_bad = p["at_Hz_axis"][1]
    assert p["min_re_axis_N_s_per_m"][1] < 0, p
    for f, sign in ((f_bad, -1.0), (0.5, 1.0)):
        w_sim, w_lin = zw.sine_work(lib, lin, 1, f, 0.02)
        assert np.sign(w_sim) == sign and np.sign(w_lin) == sign, (f, w_sim, w_lin)
        assert abs(w_sim / w_lin - 1.0) < 0.1, (f, w_sim, w_lin)


def test_infeasible_request_is_marked_not_computed(lib, lins):
    """A request eq. (64) refuses (a damping below its bound) is marked infeasible on the map, with the reason."""
    ps = lins["backstepping"].pose
    rec, lin = zw.grid_point(lib, ps, 6000.0, 1.0)
    assert rec["status"] == "infeasible" and "eq. (64)" in rec["reason"] and lin is None


def test_lugre_plant_is_refused(lib):
    sc = scenario.load("disturbance", ["params.friction_lugre=1"])
    with pytest.raises(birthsim.errors.InfeasibleScenarioError, match="friction_lugre = 1"):
        lz.pose(lib, sc, "impedance")


@pytest.mark.parametrize("args, words", [
    (["--K", "0:100:3"], ["--K", "lo = 0", "(0,"]),
    (["--B", "10:5:3"], ["--B", "hi = 5", "lo = 10"]),
    (["--K", "100:200:500"], ["--K", "n = 500", str(zw.GRID_MAX)]),
    (["--load", "600,0"], ["--load", "600", "500"]),
    (["--t", "-1"], ["--t", "-1"]),
    (["--K", "-5:100:3"], ["--K", "lo = -5", "(0, 1e+06]"]),          # a value starting with '-': its bound named
    (["--B", "-1:10:2"], ["--B", "lo = -1", "(0,"]),
    (["--load", "-600,0"], ["--load", "600", "500"]),
    (["--controller", "nope"], ["nope", "backstepping"]),
    (["--validate", "--speed-fraction", "0"], ["--speed-fraction", "(0, 1]"]),
])
def test_bad_arguments_are_refused_in_one_line(args, words, capsys, tmp_path):
    assert zw.main(args + ["--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("zwidth:"), err
    for w in words:
        assert w in err, (w, err)
    assert not list(tmp_path.iterdir())                            # nothing written


def test_out_that_is_a_file_is_refused_in_one_line(capsys, tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    assert zw.main(["--out", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "is a file" in err, err


def test_command_writes_the_figure_and_json(tmp_path):
    import json
    rc = zw.main(["--controller", "impedance", "--K", "1500", "--B", "250", "--out", str(tmp_path)])
    assert rc == 0
    rep = json.loads((tmp_path / "zwidth.json").read_text())
    rec = rep["controllers"]["impedance"]
    assert rec["zwidth_map"][0]["status"] in zw.STATUS_STYLE
    assert (tmp_path / "impedance_impedance.png").stat().st_size > 0
    assert (tmp_path / "zwidth_impedance.png").stat().st_size > 0
    assert zw.STATUS_CODE[rec["zwidth_map"][0]["status"]] in (tmp_path / "zwidth_impedance.txt").read_text()
    assert set(rec["equilibrium"]) == set(lz.state_names(lz.pose(birthsim.load(), scenario.load("disturbance"),
                                                                   "impedance").p_plant))
    assert len(rec["equilibrium"]) == L.STATE.size - 2 + L.XI.size


def test_different_controller_valve_map_is_refused(lib):
    """The valve chain is taken as an exact inverse: a controller map other than the plant's is refused."""
    from birthsim.errors import ScenarioError
    sc = scenario.load("disturbance", ["valves.controller='../data/valve/mpye5_m5_010b_synthetic_Ps6bar.csv'"])
    with pytest.raises(ScenarioError, match="valve maps differ"):
        lz.pose(lib, sc, "impedance")


def test_unknown_option_is_refused_in_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        zw.main(["--frequency", "3"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--frequency" in err, err


def test_infeasible_pose_request_is_refused_by_the_command(capsys, tmp_path):
    """The pose's own request goes through the controller's tuning checks first: refused in one line, exit 1."""
    rc = zw.main(["--controller", "backstepping", "--no-map", "--set", "schedule.B_cl1=[1, 1, 1, 1, 1, 1]",
                  "--out", str(tmp_path)])
    assert rc == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "eq. (64)" in err and "B_cl1 = 1" in err, err


def test_values_starting_with_a_minus_reach_their_option():
    """zwidth.join_negative_values: '--K -5:100:3' is '--K=-5:100:3'; an option after it stays an option."""
    assert zw.join_negative_values(["--K", "-5:100:3", "--no-map"]) == ["--K=-5:100:3", "--no-map"]
    assert zw.join_negative_values(["--load", "-50,50"]) == ["--load=-50,50"]
    assert zw.join_negative_values(["--K", "--no-map"]) == ["--K", "--no-map"]
