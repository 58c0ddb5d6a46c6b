"""Runs in lanes (birthsim_simulate_lanes, birthsim.batch.lanes) against the one-by-one runs.

``exact`` mode evaluates the transcendental functions with the scalar libm per lane and
every other operation as the scalar code does it (same order, no contraction), so each lane
must equal its birthsim_simulate run bit for bit, on every instruction set the CPU runs.
``fast`` mode takes glibc's vector math (libmvec, within 4 ulp of libm per call); those
last-bit differences go round the closed loop, so a fast lane equals its scalar run to a
stated tolerance only.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from birthsim import scenario, sim
from birthsim.batch import lanes, runner, spec as spec_mod
from birthsim.errors import DivergenceError
from birthsim_models import layout as L
from birthsim_models import params

from test_sweep import SHORT, sweep_text

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def isas(lib):
    """The instruction sets this CPU runs (the baseline always)."""
    best = lanes.ISAS[lanes.best_isa(lib)]
    return [name for name, v in lanes.ISAS.items() if v <= best]


@pytest.fixture(scope="module")
def case(lib):
    """The disturbance scenario shortened to 1.5 s (the sweep tests' SHORT) and 11 plant draws of the
    Monte Carlo study's distributions: 8 + 3 lanes, so the lane count does not divide the runs."""
    sp = spec_mod.load(REPO / "sweeps" / "monte_carlo.toml", SHORT)
    tasks = [t for t in spec_mod.expand(sp) if t["controller"] == sp.controllers[0]][:11]
    sc = scenario.validate(tasks[0]["scenario"], "<lanes>")
    p_ctl = sc.p_ctl()
    plants = [params.pack({**sc.params, **t["plant"]}) for t in tasks]
    return sc, p_ctl, plants


def _scalar(lib, sc, controller, inp, p_plant, p_ctl):
    try:
        return sim.simulate(lib, sc, controller, progress=False, inputs=inp, p_plant=p_plant, p_ctl=p_ctl)
    except DivergenceError as exc:
        return exc


@pytest.mark.parametrize("controller", sim.CONTROLLERS)
def test_exact_lanes_equal_scalar_runs_bit_for_bit(lib, case, isas, controller):
    """11 plant draws (two calls: 8 lanes and 3), each lane bit for bit its birthsim_simulate run
    (log, final state, status), on SSE2, AVX2 and AVX-512F where the CPU has them."""
    sc, p_ctl, plants = case
    inp = sim.prepare(lib, sc, p_ctl, [controller])
    ref = [_scalar(lib, sc, controller, inp, p, p_ctl) for p in plants]
    assert all(r.status == "ok" for r in ref)
    assert len({float(r.log[-1, L.LOG.index("y1")]) for r in ref}) == len(plants)   # the draws differ
    for isa in isas:
        got = lanes.simulate(lib, sc, controller, inp, plants, p_ctl, mode="exact", isa=isa)
        assert len(got) == len(plants)
        for i, (g, r) in enumerate(zip(got, ref, strict=True)):
            assert g.status == r.status
            assert np.array_equal(g.log, r.log), f"{isa}, run {i}: log differs from the scalar run"
            assert np.array_equal(g.x_final, r.x_final), f"{isa}, run {i}: final state differs"
            assert np.array_equal(g.pos, r.pos)


# fast mode: libmvec's last-bit differences through 1.5 s of closed loop.  The state stays within
# 1e-9 of each column's largest magnitude (measured: ~1e-12 for the pressures and positions); the
# voltages, through the inverse map's sqrt of a near-zero flow fraction, within 1e-6.
FAST_STATE_TOL = 1e-9
FAST_LOG_TOL = 1e-6


def test_fast_lanes_equal_scalar_runs_to_rounding(lib, case):
    sc, p_ctl, plants = case
    controller = sim.CONTROLLERS[0]
    inp = sim.prepare(lib, sc, p_ctl, [controller])
    got = lanes.simulate(lib, sc, controller, inp, plants, p_ctl, mode="fast")
    for i, (g, p) in enumerate(zip(got, plants, strict=True)):
        r = _scalar(lib, sc, controller, inp, p, p_ctl)
        scale = np.max(np.abs(r.log), axis=0) + np.finfo(float).tiny
        err = np.max(np.abs(g.log - r.log), axis=0) / scale
        x = L.LOG["x"]
        assert np.max(err[x]) <= FAST_STATE_TOL, f"run {i}: state differs by {np.max(err[x]):.3g} of its scale"
        assert np.max(err) <= FAST_LOG_TOL, f"run {i}: log differs by {np.max(err):.3g} of its scale"


def test_a_diverging_lane_is_masked_and_reported_while_the_others_go_on(lib, case):
    """Lane 2 gets a lateral force far beyond what the cylinders hold: it stops with the status,
    the periods, the final state and the log birthsim_simulate gives it; the other lanes run to the
    end, bit for bit their own scalar runs (exact mode)."""
    sc, p_ctl, plants = case
    controller = sim.CONTROLLERS[0]
    inp = sim.prepare(lib, sc, p_ctl, [controller])
    n = inp.t.size
    k = 5
    plants = plants[:k]
    fext = [np.ascontiguousarray(inp.fext) for _ in range(k)]
    bad = fext[2].copy()
    bad[200:, :] = 5.0e4            # N, from 0.2 s on
    fext[2] = bad
    drv = lib.driver
    maps = (sc.valve_map("plant").vector, sc.valve_map("controller").vector)
    ref, sched = np.ascontiguousarray(inp.ref), np.ascontiguousarray(inp.sched)
    scalar = []
    for i in range(k):
        x = sim.initial_state(lib, sc, plants[i])
        xi = np.zeros(L.XI.size)
        log = np.zeros((n, L.LOG.size))
        status, done = drv.simulate(controller, sc.n_sub, sc.dt_plant, plants[i], p_ctl, x, xi, ref, sched,
                                    fext[i], log, None, map_plant=maps[0], map_ctl=maps[1])
        scalar.append((status, done, x, xi, log))
    assert scalar[2][0] != 0 and scalar[2][1] < n           # the scalar run of lane 2 stops early
    assert all(s[0] == 0 and s[1] == n for j, s in enumerate(scalar) if j != 2)
    xs = [sim.initial_state(lib, sc, p) for p in plants]
    xis = [np.zeros(L.XI.size) for _ in plants]
    logs = [np.zeros((n, L.LOG.size)) for _ in plants]
    got = lanes.simulate_raw(lib, controller, sc.n_sub, sc.dt_plant, plants, [p_ctl] * k, [maps[0]] * k,
                             [maps[1]] * k, xs, xis, [ref] * k, [sched] * k, fext, logs, mode="exact")
    for i in range(k):
        status, done, x, xi, log = scalar[i]
        assert got[i] == (status, done), f"lane {i}: {got[i]}, scalar ({status}, {done})"
        assert np.array_equal(xs[i], x) and np.array_equal(xis[i], xi), f"lane {i}: final state differs"
        assert np.array_equal(logs[i][:done], log[:done]), f"lane {i}: log differs"
        assert not logs[i][done:].any(), f"lane {i}: rows written after its stop"


def test_lanes_report_a_stopped_run_as_sim_simulate_raises_it(lib, case):
    """Through birthsim.batch.lanes.simulate: the same DivergenceError (message, time, state, log) for
    a plant that leaves the model (negative viscous friction: it accelerates itself beyond the speed
    bound) and one that diverges (a thousandth of the carriage mass: non-finite within a period)."""
    sc, p_ctl, plants = case
    controller = sim.CONTROLLERS[0]
    inp = sim.prepare(lib, sc, p_ctl, [controller])
    runaway, light = plants[0].copy(), plants[0].copy()
    runaway[params.INDEX["F_v1"]] = -2000.0      # N s/m
    light[params.INDEX["M"]] = 0.002             # kg
    plants = [plants[1], runaway, plants[2], light, plants[3]]
    ref = [_scalar(lib, sc, controller, inp, p, p_ctl) for p in plants]
    assert "out of the model" in str(ref[1]) and "diverged" in str(ref[3])
    got = lanes.simulate(lib, sc, controller, inp, plants, p_ctl, mode="exact")
    for j in (1, 3):
        assert isinstance(got[j], DivergenceError)
        assert str(got[j]) == str(ref[j]) and got[j].t == ref[j].t
        assert np.array_equal(got[j].state, ref[j].state, equal_nan=True)
        assert np.array_equal(got[j].log.log, ref[j].log.log)
    for j in (0, 2, 4):
        assert got[j].status == "ok" and np.array_equal(got[j].log, ref[j].log)
    # every lane of a call stopping (here a call of one, as --rerun makes it): the same report
    for j in (1, 3):
        alone = lanes.simulate(lib, sc, controller, inp, [plants[j]], p_ctl, mode="exact")[0]
        assert isinstance(alone, DivergenceError) and str(alone) == str(ref[j])
        assert np.array_equal(alone.state, ref[j].state, equal_nan=True)


def test_bad_lane_arguments_are_refused(lib, case):
    sc, p_ctl, plants = case
    inp = sim.prepare(lib, sc, p_ctl, [sim.CONTROLLERS[0]])
    with pytest.raises(ValueError, match="runs in one lane call"):
        lanes.simulate_raw(lib, sim.CONTROLLERS[0], sc.n_sub, sc.dt_plant, [], [], [], [], [], [], [], [], [], [])
    with pytest.raises(ValueError, match="lane mode 'quick'"):
        lanes.simulate(lib, sc, sim.CONTROLLERS[0], inp, plants[:1], p_ctl, mode="quick")
    with pytest.raises(ValueError, match="instruction set 'neon'"):
        lanes.simulate(lib, sc, sim.CONTROLLERS[0], inp, plants[:1], p_ctl, isa="neon")


def _rows(out):
    rows = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    return {r["id"]: r for r in rows}


def test_sweep_in_lanes_equals_the_scalar_sweep(tmp_path):
    """The sweep tests' small sweep (3 plants x 2 K_cl x 2 controllers: 12 runs, 3 per lane call) with
    --lanes exact gives the scalar sweep's table and metrics bit for bit; --lanes fast the same table
    shape and statuses, metrics to rounding; --rerun of a lane row reproduces it."""
    f = tmp_path / "small.toml"
    f.write_text(sweep_text())
    reps = {m: runner.run_sweep(f, tmp_path / m, engine="serial", figures=False, lanes=m)
            for m in ("off", "exact", "fast")}
    assert all(r.complete for r in reps.values())
    rows = {m: _rows(tmp_path / m) for m in reps}
    assert {r["backend"] for r in rows["off"].values()} == {"compiled"}
    assert all(r["backend"].startswith("compiled/lanes") and r["backend"].endswith("-exact")
               for r in rows["exact"].values())
    for i, r in rows["off"].items():
        e, fa = rows["exact"][i], rows["fast"][i]
        for k in runner.COMPARED:
            assert e[k] == r[k], f"{i}: {k} differs in exact lanes"
        assert fa["status"] == r["status"]
        for k, v in r["summary"].items():
            if v is not None:
                assert fa["summary"][k] == pytest.approx(v, rel=1e-6, abs=1e-9), f"{i}: {k}"
    read = lambda m: list(csv.reader((tmp_path / m / "results.csv").open()))          # noqa: E731
    assert read("exact") == read("off")
    assert read("fast")[0] == read("off")[0] and len(read("fast")) == len(read("off"))
    row = next(iter(rows["fast"].values()))
    _, diffs = runner.rerun(row)
    assert diffs == []


def test_each_friction_law_has_its_kernel_and_mixed_calls_are_grouped(lib, case):
    """Plants of both friction laws in one list: the LuGre runs go through the LuGre kernel, the
    eq. (9) runs through theirs (one law per lane call), each bit for bit its scalar run (exact
    mode), in the order given; a raw lane call that mixes the laws is refused, naming them."""
    sc, p_ctl, plants = case
    controller = sim.CONTROLLERS[0]
    inp = sim.prepare(lib, sc, p_ctl, [controller])
    mixed = [plants[0], params.pack({"friction_lugre": 1.0}, base=plants[1]), plants[2]]
    got = lanes.simulate(lib, sc, controller, inp, mixed, p_ctl, mode="exact")
    for i, (g, p) in enumerate(zip(got, mixed, strict=True)):
        r = _scalar(lib, sc, controller, inp, p, p_ctl)
        assert g.status == r.status == "ok"
        assert np.array_equal(g.log, r.log), f"run {i} (friction_lugre = {p[params.INDEX['friction_lugre']]})"
    assert not np.array_equal(got[1].log, _scalar(lib, sc, controller, inp, plants[1], p_ctl).log)
    n = inp.t.size
    args = [[np.ascontiguousarray(a) for a in (inp.ref, inp.sched, inp.fext)] for _ in mixed]
    with pytest.raises(ValueError, match=r"one friction law; friction_lugre = \[0, 1, 0\]"):
        lanes.simulate_raw(lib, controller, sc.n_sub, sc.dt_plant, mixed, [p_ctl] * 3, [None] * 3, [None] * 3,
                           [sim.initial_state(lib, sc, p) for p in mixed], [np.zeros(L.XI.size) for _ in mixed],
                           [a[0] for a in args], [a[1] for a in args], [a[2] for a in args],
                           [np.zeros((n, L.LOG.size)) for _ in mixed])


def test_reused_log_buffers_give_the_same_runs(lib, case):
    """lanes.LogBuffers: the runs logged into reused (uncleared) memory equal those logged into new
    zeroed arrays bit for bit, call after call (the second call writes over the first's rows); a
    larger call grows the block."""
    sc, p_ctl, plants = case
    controller = sim.CONTROLLERS[0]
    inp = sim.prepare(lib, sc, p_ctl, [controller])
    want = lanes.simulate(lib, sc, controller, inp, plants[:4], p_ctl, mode="exact")
    bufs = lanes.LogBuffers()
    first = lanes.simulate(lib, sc, controller, inp, plants[4:8], p_ctl, mode="exact", logs=bufs)
    first_log = first[0].log
    again = lanes.simulate(lib, sc, controller, inp, plants[:4], p_ctl, mode="exact", logs=bufs)
    assert np.shares_memory(again[0].log, first_log)             # the same memory, written again
    for g, w in zip(again, want, strict=True):
        assert np.array_equal(g.log, w.log) and np.array_equal(g.x_final, w.x_final)
    more = lanes.simulate(lib, sc, controller, inp, plants, p_ctl, mode="exact", logs=bufs)
    assert len(more) == len(plants) and np.array_equal(more[1].log, want[1].log)


def test_fast_kernels_invert_each_shared_denominator_once():
    """codegen/lanes.py kernel(fast=True): a denominator that divides twice is inverted once and
    multiplied (also when CasADi reuses its work slot afterwards), one that divides once stays a
    division; the exact kernel divides every time."""
    import casadi as ca
    from birthsim_codegen import lanes as emit_lanes
    x = ca.SX.sym("x", 4)
    d, e = x[2] * x[3], x[3] + 1
    f = ca.Function("f", [x], [ca.vertcat(x[0] / d, x[1] / d, (x[0] / e) / d)], {"cse": True})
    fast, exact = emit_lanes.kernel(f, "f_fast", True), emit_lanes.kernel(f, "f")
    assert fast.count("BL_SPLAT(1.) / ") == 1 and fast.count(" * r0;") == 3 and fast.count(" / ") == 2
    assert exact.count(" / ") == 4 and "r0" not in exact
