"""Today's generated functions against their recorded values (tests/data/robot_reference.npz).

The reference the models generated from a robot file must reproduce (issue 24, section 4): every
function of the library, at the recorded inputs (a few hundred seeded points of each function's
domain, every switch of the parameter table), within RTOL relative plus ATOL_RANGE of each output
element's range over the points (``tests/data/robot_reference.py``, which records it again with
``.venv/bin/python tests/data/robot_reference.py --record``).  The comparison itself is tested: it
finds a value moved by 1e-9 and a function missing from the reference.
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

import birthsim
from birthsim import valve_maps
from birthsim_models import params

DATA = Path(__file__).resolve().parent / "data"


def _recorder():
    spec = importlib.util.spec_from_file_location("robot_reference", DATA / "robot_reference.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


rr = _recorder()


@pytest.fixture(scope="module")
def reference():
    return rr.load(DATA / "robot_reference.npz")


@pytest.fixture(scope="module")
def lib():
    return birthsim.load()


def test_every_function_equals_its_recorded_values(lib, reference):
    meta, arrays = reference
    problems = rr.compare(lib, meta, arrays, valve_maps.default())
    assert not problems, "\n".join(problems[:20]) + f"\n(re-record: {meta['command']})"


def test_the_reference_covers_the_library(lib, reference):
    """Every function of the library, at least 300 points each, every output; the file below 2 MB."""
    meta, arrays = reference
    assert set(meta["functions"]) == set(lib.functions)
    assert meta["points"] >= 300 and (DATA / "robot_reference.npz").stat().st_size < 2 << 20
    for fn, m in meta["functions"].items():
        for v in m["variants"]:
            for k in m["outputs"]:
                a = arrays[f"out/{fn}/{v}/{k}"]
                assert a.shape[0] == meta["points"] and np.all(np.isfinite(a)), (fn, v, k)
    # each switch of the parameter table is recorded where it changes something
    used = {v for m in meta["functions"].values() for v in m["variants"]}
    assert used == set(meta["variants"]) and len(used) == 1 + sum(1 for q in params.PARAMS if q.choices)


def test_the_points_are_inside_the_domain(reference):
    """Pistons inside the stroke, pressures in [P_atm, P_s], temperatures positive, voltages 0-10 V."""
    _, arrays = reference
    from birthsim_models import layout as L
    p = params.as_dict(params.defaults())
    P_s = next(q.default for q in params.VALVE_SYNTH if q.name == "P_s")
    q = arrays["in/q"]
    assert np.all(np.abs(q) <= np.array([p["l1"], p["l2"]]) / 2)
    x = arrays["in/x"]
    P = L.STATE.take(x, "P")
    assert np.all((P >= p["P_atm"]) & (P <= P_s)) and np.all((arrays["in/P"] >= p["P_atm"]) & (arrays["in/P"] <= P_s))
    assert np.all(L.STATE.take(x, "T") > 0) and np.all(np.abs(L.STATE.take(x, "q")) <= [p["l1"] / 2, p["l2"] / 2])
    assert np.all((arrays["in/U"] >= 0) & (arrays["in/U"] <= 10))
    # the inputs spread: every element takes hundreds of distinct values
    for key in ("in/q", "in/x", "in/meas", "in/ref"):
        assert min(len(np.unique(c)) for c in arrays[key].T) >= 250, key


def test_the_comparison_finds_a_small_change(lib, reference):
    meta, arrays = reference
    moved = dict(arrays)
    key = "out/plant_step/nominal/x_next"
    a = moved[key].copy()
    a[17, 4] *= 1 + 1e-9                      # one chamber pressure after one step, by 1e-9 relative
    moved[key] = a
    problems = rr.compare(lib, meta, moved, valve_maps.default())
    assert len(problems) == 1 and problems[0].startswith("plant_step [nominal]: output x_next[4] differs at 1 of")
    fewer = {**meta, "functions": {k: v for k, v in meta["functions"].items() if k != "fkm"}}
    assert any("['fkm']" in p for p in rr.compare(lib, fewer, arrays, valve_maps.default()))
