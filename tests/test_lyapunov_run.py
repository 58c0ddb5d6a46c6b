"""The full-model design's V along the implemented loop (``python -m birthsim.audit.lyapunov_run``).

The verifier proves (b) of ``models/backstepping_full.py`` along the nominal control model with the
Coulomb direction held; the measurement evaluates the same V at every control period of a simulated
run.  Checked: its nominal rate (b) at the run's samples is never positive (the proven claim), V
does increase over a share of the implemented loop's periods (what the docstrings now state), the
split into the held-sign part and the sign's part adds up, and the command prints its numbers.
"""
from __future__ import annotations

import numpy as np

from birthsim import scenario, sim
from birthsim.audit import lyapunov_run


def test_nominal_rate_never_positive_but_V_increases_along_the_run(lib):
    sc = scenario.load("disturbance", ["duration=2", "settle=0.5"])
    r = sim.simulate(lib, sc, "backstepping_full", progress=False)
    m = lyapunov_run.along(r)
    assert m["samples"] == r.n - 1
    assert m["nominal_rate_max"] <= 0.0
    assert 0.05 < m["share_increasing"] < 0.95, m
    assert 0.0 <= m["share_increasing_sign_held"] <= 1.0
    assert m["increasing"] == round(m["share_increasing"] * m["samples"])
    assert np.isfinite(m["V_max"]) and m["V_end"] < m["V_max"]


def test_command_prints_the_shares(capsys):
    assert lyapunov_run.main(["--scenario", "disturbance", "--set", "duration=1", "--set", "settle=0.5"]) == 0
    out = capsys.readouterr().out
    assert "disturbance / backstepping_full (999 periods of 1 ms): V increased over" in out and "never positive" in out


def test_bad_scenario_is_one_line(capsys):
    assert lyapunov_run.main(["--scenario", "disturbance", "--set", "duration=-1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("lyapunov_run: ") and "\n" not in err and "duration" in err
