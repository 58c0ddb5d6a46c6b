"""Tuning helpers (issue 12, item 4): the feasible damping region of each controller's tuning, every
violated bound named, the workspace map; eq. (64) refusals naming every violated bound."""
from __future__ import annotations

import re

import numpy as np
import pytest

from birthsim import feasibility, scenario, sim, tune
from birthsim.errors import InfeasibleGainsError
from birthsim_models import params

P0 = params.as_dict(params.defaults())
REL = 1e-6        # the bisection's answers, against eq. (64)'s closed forms and the margins' sign changes


def _sample_points(lib, rng, n=6):
    """Positions inside the workspace (with the reference of 7.2 first)."""
    half = np.array([P0["l1"], P0["l2"]]) / 2
    out = [np.array([0.35, -0.005])]
    while len(out) < n:
        q = rng.uniform(-0.9 * half, 0.9 * half)
        if np.all(lib.workspace_margins(q=q) > 0.01):
            out.append(lib.fkm(q=q))
    return out


@pytest.mark.parametrize("controller", ["backstepping", "impedance"])
@pytest.mark.parametrize("K_cart", [(2500.0, 2500.0), (1500.0, 3000.0), (800.0, 200.0)])
def test_region_matches_eq64_at_sample_points(lib, rng, controller, K_cart):
    """The smallest dampings are eq. (64)'s 2 sqrt(m1 (K_cl1 - m1)) and 2 sqrt(M (K_cl2 - M)) (read off
    the margins at zero damping), and the margins change sign there."""
    for pos in _sample_points(lib, rng):
        reg = tune.region(lib, controller, pos, K_cart)
        q = lib.ikm(pos=pos)
        g = lib.gain_tuning(q=q, K_cart=K_cart, B_cl=[0.0, 0.0])
        assert np.allclose(reg.K_cl, [g.K_cl1, g.K_cl2])
        if not (g.margins[0] > 0 and g.margins[1] > 0):
            assert not reg.stiffness_ok and reg.B1_min is None
            continue
        assert reg.box
        for i, b_min in ((0, reg.B1_min), (1, reg.B2_min)):
            closed = -g.margins[2 + i]              # margin = B - 2 sqrt(m (K - m)) at B = 0
            assert abs(b_min - closed) <= REL * closed, (pos, i, b_min, closed)
            B = np.array([reg.B1_min, reg.B2_min]) * (1 + REL)
            assert (lib.gain_tuning(q=q, K_cart=K_cart, B_cl=B).margins >= 0).all()
            B[i] = b_min * (1 - REL)
            assert lib.gain_tuning(q=q, K_cart=K_cart, B_cl=B).margins[2 + i] < 0


def test_full_controller_region_boundary(lib, rng):
    """backstepping_full: lambda_min(J^-T diag(B) J^-1) >= M; the printed boundary B_cl2(B_cl1) is where
    its margin changes sign, and the smallest dampings bound the region from below."""
    for pos in _sample_points(lib, rng, 4):
        reg = tune.region(lib, "backstepping_full", pos, (2500.0, 2500.0))
        q = lib.ikm(pos=pos)

        def ok(b1, b2):
            return (lib.cartesian_tuning(q=q, K_cart=[2500.0, 2500.0], B_cl=[b1, b2], K_clxy=0.0).margins >= 0).all()

        assert not ok(reg.B1_min * (1 - REL), tune.B_CL_MAX) and ok(reg.B1_min * (1 + REL), tune.B_CL_MAX)
        assert not ok(tune.B_CL_MAX, reg.B2_min * (1 - REL)) and ok(tune.B_CL_MAX, reg.B2_min * (1 + REL))
        for b1, b2 in reg.curve:
            assert ok(b1, b2 * (1 + REL)) and (b2 == 0 or not ok(b1, b2 * (1 - REL)))


def test_cli_prints_every_violated_bound(capsys):
    assert tune.main(["--K", "1", "--controller", "backstepping"]) == 0
    out = capsys.readouterr().out
    assert out.count("VIOLATED") == 2 and "K_cl1 > M r2^2" in out and "K_cl2 > M" in out
    assert "no damping makes this stiffness feasible here" in out
    assert tune.main(["--K", "2000", "--B", "10,10", "--controller", "impedance"]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if "request" in ln)
    assert "INFEASIBLE" in line and "eq. 64, third" in line and "eq. 64, fourth" in line, line


def test_cli_region_is_the_tuning_margins(lib, capsys):
    """The printed smallest dampings are those of tune.region, which test_region_matches_eq64 checks."""
    assert tune.main(["--K", "2500", "--pos", "0.30,-0.02", "--controller", "backstepping"]) == 0
    out = capsys.readouterr().out
    m = re.search(r"smallest dampings: B_cl1 = ([0-9.e+]+) N s/m, B_cl2 = ([0-9.e+]+) N s/m", out)
    g = lib.gain_tuning(q=lib.ikm(pos=[0.30, -0.02]), K_cart=[2500.0, 2500.0], B_cl=[0.0, 0.0])
    assert np.allclose([float(m.group(1)), float(m.group(2))], -g.margins[2:], rtol=1e-5), out


def test_cli_draws_the_workspace_map(tmp_path, capsys):
    out = tmp_path / "map.svg"
    assert tune.main(["--K", "3000", "--out", str(out), "--map-points", "9"]) == 0
    assert out.stat().st_size > 1000 and "<svg" in out.read_text()[:500]


@pytest.mark.parametrize("argv, fragment", [
    (["--K", "abc"], "--K 'abc': 'abc' is not a number (N/m)"),
    (["--K", "-5"], "--K '-5': -5 N/m is outside [0, 1e+06] N/m"),
    (["--K", "2000", "--pos", "0.6,0"], "--pos 0.6,0 m is outside the workspace: violated stroke y2"),
    (["--K", "2000", "--pos", "0.3"], "--pos '0.3': expected V1,V2"),
    (["--K", "2000", "--out", "m.jpg"], "--out m.jpg: the format is named by the suffix"),
    (["--K", "2000", "--Kxy", "100", "--controller", "backstepping"], "renders diag(K_clx, K_cly)"),
    (["--K", "2000", "--param", "M=-1"], "--param: M = -1 kg is outside [0.05, 50] kg"),
    (["--K", "2000", "--B", "1e9,1"], "--B '1e9,1': 1e9 N s/m is outside [0, 100000] N s/m"),
])
def test_cli_refuses_bad_input_in_one_line(capsys, argv, fragment):
    assert tune.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and fragment in err, err


def test_eq64_refusal_names_every_violated_bound(lib):
    q = lib.ikm(pos=[0.35, -0.005])
    with pytest.raises(InfeasibleGainsError) as exc:
        feasibility.gains(lib, q, [2000, 2000], [10, 10])
    msg = str(exc.value)
    bounds = [float(b) for b in re.findall(r"bound ([-+0-9.eE]+)", msg)]
    g = lib.gain_tuning(q=q, K_cart=[2000, 2000], B_cl=[0.0, 0.0])
    assert "B_cl1 = 10 violates" in msg and "B_cl2 = 10 violates" in msg
    assert np.allclose(bounds, -g.margins[2:], rtol=1e-5), msg
    with pytest.raises(InfeasibleGainsError, match="K_cl1 = .* violates .*; and K_cl2 = .* violates"):
        feasibility.gains(lib, q, [1, 1], [300, 400])


def test_schedule_refusal_names_every_bound_and_the_other_periods(lib):
    sc = scenario.load("disturbance", ["schedule.B_cl1=[10.0, 250.0, 250.0, 10.0, 10.0, 500.0]",
                                       "schedule.B_cl2=[10.0, 500.0, 500.0, 1000.0, 1000.0, 1000.0]"])
    with pytest.raises(InfeasibleGainsError) as exc:
        sim.prepare(lib, sc, sc.p_ctl(), ["backstepping"])
    msg = str(exc.value)
    assert "period 1 of the schedule" in msg and "eq. 64, third" in msg and "eq. 64, fourth" in msg, msg
    assert msg.endswith("periods 4, 5 are refused as well"), msg
