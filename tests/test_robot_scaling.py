"""The synthetic 6-cylinder chain of ``benchmarks/robot_scaling.py`` (issue 24, Targets: how cost grows).

The robot file the benchmark writes validates through the reader (schema, reach of each cylinder over its
joint's range, the valve map reaching the supply), has six links, six joints and six cylinders, its plant's
split RK4 step is finite at the benchmark's start state, and the full-model law refuses it by name (six
cylinders for three task coordinates).  No timing is asserted: the timings are the benchmark's output.
"""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from birthsim_codegen import robot_file
from birthsim_models import robot_control as RC

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench():
    path = REPO / "benchmarks" / "robot_scaling.py"
    spec = importlib.util.spec_from_file_location("birthsim_bench_robot_scaling", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def test_chain_validates_and_steps(bench, tmp_path):
    path = bench.write_chain(tmp_path)
    r = robot_file.load(path)
    n = bench.CHAIN_LINKS
    assert (len(r.bodies), len(r.joints), len(r.cylinders), len(r.valves)) == (n, n, n, 2 * n)
    assert r.coordinates() == [f"theta{i}" for i in range(1, n + 1)]
    r2, pl, fns = bench.plant_of(path)
    x, U, F, p = bench.start(pl)
    assert pl.n == n and x.shape == (pl.state.size,)
    x1 = np.array(fns["plant_step"](x, U, F, bench.H, p)).ravel()
    assert x1.shape == x.shape and np.all(np.isfinite(x1))
    assert not np.array_equal(x1, x)           # under gravity and 4 bar in each chamber the arm moves
    with pytest.raises(RC.ControlRequestError, match=f"{n} cylinders for 3 task coordinates"):
        RC.build(r2)
