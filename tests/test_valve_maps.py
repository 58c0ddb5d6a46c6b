"""Valve maps as run-time data (issue 12, item 2): per run, plant and controller apart, no regeneration.

- default-map results unchanged: function outputs and closed-loop logs against
  ``tests/data/valve_map_reference.npz``, written by the library of commit 3a72c9f (the map
  compiled in as casadi_interpn constants) before the map became an input: seeded points of
  valve_flow, valve_voltage, plant_rhs, plant_step and the three controllers (default and
  perturbed parameters, two points per function outside the grid), and 2 s runs of the
  disturbance scenario (three controllers with ideal sensing, backstepping with rig
  sensing: birthsim_rig_advance), every 200th log row and the final state.  Observed: bit
  for bit; held to 1e-12 (functions) and 1e-9 (logs) relative.  The rig-sensing run's log
  and final state (run 3) were refreshed with the algebraic kinematics and again with the
  point-mass form of eq. (5) (dynamics.forward_dynamics; it moved by 4.4e-3 of each column's
  largest value): its quantized sensors move it by about 1e-2 relative under a change of one
  ulp in any parameter (tests/test_fast_paths.py holds the other runs to the previous sources);
- compiled (C lookup) and CasADi (parametric interpolants) agree on maps other than the
  default: coarser uniform grids, a non-uniform voltage grid (binary search), scaled flows;
- the plant's and the controller's maps go where they belong (replay of a run), and a plant
  map with the flows scaled by g is the plant parameter valve_gain = g (physics check);
- bad maps are refused with one line naming the file, the value and the bound, at every
  entry (file reader, packed vector, C driver, the run's command line);
- using a user's map changes nothing in generated/ and builds nothing;
- scenario keys ``[valves]`` (relative to the scenario file), sweep grids over them, and
  ``python -m birthsim.valve plot``.
"""
from __future__ import annotations

import ctypes
import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from birthsim import loader, run, scenario, sim, symbolic, valve_maps
from birthsim.batch import spec as sweep_spec, worker
from birthsim_codegen import valve_map as vm_file
from birthsim_models import layout as L
from birthsim_models import params, valve_data

from conftest import (GENERATED, REPO, Sampler, assert_close, perturbed_params, previous_inputs,
                      previous_log_columns)

REFERENCE = Path(__file__).parent / "data" / "valve_map_reference.npz"
MAP_FUNCTIONS = ["valve_flow", "valve_voltage", "plant_rhs", "plant_step", "backstepping", "impedance",
                 "backstepping_full"]
SHORT = ["duration=0.3", "settle=0.1", "force.y_on=0.05", "force.x_on=0.1", "force.y_off=0.2",
         "force.x_off=0.25", "force.ramp=0.02", "force.measure=0.02", "force.rest=0.02"]


def _default():
    return vm_file.read(vm_file.DEFAULT_MAP)


def _write(path, U, P, Q, note="test map"):
    vm_file.write(path, U, P, Q, [note])
    return path


@pytest.fixture(scope="module")
def user_maps(tmp_path_factory):
    """Maps other than the default, as files: coarse uniform, non-uniform voltages, flows x 1.2."""
    d = tmp_path_factory.mktemp("maps")
    U, P, Q = _default()
    idx = sorted(set(range(0, 90, 3)) | set(range(90, 111)) | set(range(111, U.size, 3)) | {U.size - 1})
    return {"coarse": valve_maps.load(_write(d / "coarse.csv", U[::4], P[::3], Q[::3, ::4])),
            "nonuniform": valve_maps.load(_write(d / "nonuniform.csv", U[idx], P[::2], Q[::2][:, idx])),  # has P_atm
            "scaled": valve_maps.load(_write(d / "scaled.csv", U, P, 1.2 * Q))}


# ----------------------------------------------------------------------------- default map unchanged

def test_default_map_function_outputs_unchanged(lib):
    ref = np.load(REFERENCE)
    outs = [k for k in ref.files if k.startswith("fn/") and "/out/" in k]
    assert {k.split("/")[1] for k in outs} == set(MAP_FUNCTIONS)
    identical = 0
    for key in outs:
        _, name, idx, _, out = key.split("/")
        prefix = f"fn/{name}/{idx}/in/"
        inputs = {k[len(prefix):]: ref[k] for k in ref.files if k.startswith(prefix)}
        fn = getattr(lib, name)
        got = fn(**previous_inputs(fn, inputs))                  # recorded before the observer (conftest)
        got = got[out] if isinstance(got, dict) else got
        got = got[:ref[key].size] if np.size(got) > ref[key].size else got      # xi_dot: the force loops'
        assert_close(got, ref[key], rtol=1e-12, scale=np.max(np.abs(ref[key])), what=f"{key} vs the old library")
        identical += np.array_equal(got, ref[key])
    print(f"{identical} of {len(outs)} outputs bit for bit")


# rig sensing as recorded: before the datasheet models (src/birthsim/sensing.py), a tracker with 1.4 mm of white
# noise per sample and no static-accuracy field, pressure sensors with an offset only; so set, the sensors read bit
# for bit as then
PREVIOUS_SENSORS = ["sensors.tracker.noise_rms=1.4e-3", "sensors.tracker.accuracy_rms=0",
                    "sensors.pressure.span_error=0", "sensors.pressure.nonlinearity=0", "sensors.pressure.hysteresis=0"]


@pytest.mark.parametrize("run_index", range(4))
def test_default_map_closed_loop_unchanged(lib, run_index):
    ref = np.load(REFERENCE)
    name, ctl, sets = (str(s) for s in ref[f"run/{run_index}/spec"])
    sc = scenario.load(name, ["duration=2", "ctl_params.ctl_full_obs=0", "ctl_params.ctl_antiwindup=0"]
                       + ([sets] if sets else []) + (PREVIOUS_SENSORS if "sensors.mode" in sets else []))
    r = sim.simulate(lib, sc, ctl, progress=False)
    want = ref[f"run/{run_index}/log"]
    got = r.log[::200][:, previous_log_columns()]      # recorded before the observer (conftest)
    assert got.shape == want.shape
    assert_close(got, want, rtol=1e-9, scale=np.max(np.abs(want), axis=0), what=f"{ctl} {sets} log vs the old library")
    assert_close(r.x_final, ref[f"run/{run_index}/x_final"], rtol=1e-9, scale=1e-6, what="final state")
    assert r.valve_maps["plant"]["sha256"] == r.valve_maps["controller"]["sha256"] == valve_maps.default().sha256


# ----------------------------------------------------------------------------- compiled vs CasADi, other maps

@pytest.mark.parametrize("map_name", ["coarse", "nonuniform", "scaled"])
@pytest.mark.parametrize("name", MAP_FUNCTIONS)
def test_compiled_equals_symbolic_with_a_user_map(name, map_name, lib, sym, rng, user_maps):
    vmap = user_maps[map_name]
    f_c, f_s = getattr(lib, name), getattr(sym, name)
    got, want = {}, {}
    for k in range(40):
        s = Sampler(lib, rng, None if k % 2 == 0 else perturbed_params(rng), valve_map=vmap)
        inputs = s.inputs_for(f_c)
        if k % 4 == 3:                        # outside the grid: clamping and saturation
            for key in ("P",):
                if key in inputs:
                    inputs[key] = s.u(0.5e5, 8e5, 4)
            for key, sl in (("x", L.STATE["P"]), ("meas", L.MEAS["P"])):
                if key in inputs:
                    inputs[key][sl] = s.u(0.5e5, 8e5, 4)
            if "q_m" in inputs:
                inputs["q_m"] = s.u(-8e-3, 8e-3, 4)
        for store, f in ((got, f_c), (want, f_s)):
            out = f(**inputs)
            for key, v in (dict(out) if isinstance(out, dict) else {"out": out}).items():
                store.setdefault(key, []).append(np.asarray(v, float))
    for key in got:
        a, b = np.stack(got[key]), np.stack(want[key])
        assert_close(a, b, 1e-12, scale=np.max(np.abs(b), axis=0), what=f"{name}.{key}, map {map_name}")


@pytest.mark.parametrize("name", ["valve_flow", "valve_voltage", "plant_rhs", "plant_step", "impedance"])
def test_parametric_lookup_equals_compiled(name, lib, rng, user_maps):
    """The CasADi lookup that reads the map input (parametric interpolants over the padded
    arrays, bisection: birthsim.symbolic.functions) against the C kernels, on every test map;
    the loader's CasADi path builds each map in (symbolic.for_map), so this one is held here."""
    f = symbolic.functions()[name]
    for vmap in [valve_maps.default(), *user_maps.values()]:
        for k in range(12):
            s = Sampler(lib, rng, valve_map=vmap)
            inputs = s.inputs_for(getattr(lib, name))
            if k % 3 == 2 and "P" in inputs:
                inputs["P"] = s.u(0.5e5, 8e5, 4)
            got = getattr(lib, name)(**inputs)
            want = f.call([inputs[n] for n in f.name_in()])
            for g, w in zip(got.values() if isinstance(got, dict) else [got], want, strict=True):
                w = np.asarray(w, float).reshape(np.shape(g))
                assert_close(g, w, 1e-12, scale=np.max(np.abs(w)), what=f"{name}, map {vmap.name}")


def test_the_lookup_reads_the_map_it_is_given(lib, user_maps):
    """Not the default: the scaled map's flows are 1.2 times the default's everywhere."""
    U = np.array([0.5, 3.0, 6.5, 9.5])
    P = np.array([1.5e5, 3e5, 4.5e5, 6.5e5])
    q0 = lib.valve_flow(U=U, P=P)
    q1 = lib.valve_flow(U=U, P=P, valve_map=user_maps["scaled"])
    assert_close(q1, 1.2 * q0, rtol=1e-9, what="scaled map")
    qc = lib.valve_flow(U=U, P=P, valve_map=user_maps["coarse"])
    assert not np.array_equal(qc, q0)


def test_symbolic_simulator_takes_the_maps(lib, sym, user_maps):
    sc = scenario.load("disturbance", ["duration=0.1", "settle=0.05", "force.n_periods=0"])
    kw = dict(valve_plant=user_maps["nonuniform"], valve_ctl=user_maps["coarse"])
    a = sim.simulate(lib, sc, "backstepping", progress=False, **kw)
    b = sim.simulate(sym, sc, "backstepping", progress=False, **kw)
    scale = np.maximum(np.abs(a.log[:, :12]), 1e-3)
    assert np.max(np.abs(a.log[:, :12] - b.log[:, :12]) / scale) < 1e-9
    assert a.valve_maps == b.valve_maps


# ----------------------------------------------------------------------------- plant and controller apart

def test_plant_and_controller_maps_go_where_they_belong(lib, user_maps):
    """Replay a run with two different maps: each period's voltages are the controller's law on
    the controller's map, each plant step the plant's map; swapped maps give other numbers."""
    sc = scenario.load("disturbance", SHORT)
    plant_map, ctl_map = user_maps["coarse"], user_maps["scaled"]
    r = sim.simulate(lib, sc, "backstepping", progress=False, valve_plant=plant_map, valve_ctl=ctl_map)
    assert r.valve_maps["plant"]["sha256"] == plant_map.sha256
    assert r.valve_maps["controller"]["sha256"] == ctl_map.sha256
    p_plant, p_ctl = sc.p_plant(), sc.p_ctl()
    x, U = r.cols("x"), r.cols("U")
    inside = [k for k in range(r.n - 1) if np.all((U[k] > 0.5) & (U[k] < 9.5))]    # no valve saturated
    assert len(inside) > 20
    for k in inside[::len(inside) // 3][:3]:
        law = dict(meas=r.cols("meas")[k], ref=r.inputs.ref[k], sched=r.inputs.sched[k], xi=r.cols("xi")[k], p=p_ctl)
        assert np.array_equal(lib.backstepping(**law, valve_map=ctl_map).U, U[k])
        assert not np.array_equal(lib.backstepping(**law, valve_map=plant_map).U, U[k])
        xs = x[k].copy()
        for _ in range(sc.n_sub):
            xs = lib.plant_step(x=xs, U=U[k], F_cart=r.inputs.fext[k], h=sc.dt_plant, valve_map=plant_map, p=p_plant)
        assert np.array_equal(xs, x[k + 1])
        other = lib.plant_step(x=x[k], U=U[k], F_cart=r.inputs.fext[k], h=sc.dt_plant, valve_map=ctl_map, p=p_plant)
        assert not np.array_equal(other, lib.plant_step(x=x[k], U=U[k], F_cart=r.inputs.fext[k], h=sc.dt_plant,
                                                        valve_map=plant_map, p=p_plant))


@pytest.mark.parametrize("sensors", ["ideal", "rig"])
def test_plant_map_with_scaled_flows_is_the_valve_gain(lib, sensors):
    """A plant map with every flow times g is the plant parameter valve_gain = g (the controller
    keeps the default map in both runs): a model error of the valves' gain, two ways."""
    g = 1.25
    U, P, Q = _default()
    scaled = valve_maps.ValveMap.from_arrays(U, P, g * Q, "default x 1.25")
    sc = scenario.load("disturbance", SHORT + [f'sensors.mode="{sensors}"'])
    a = sim.simulate(lib, sc, "backstepping", progress=False, valve_plant=scaled)
    b = sim.simulate(lib, scenario.load("disturbance", SHORT + [f'sensors.mode="{sensors}"', f"params.valve_gain={g}"]),
                     "backstepping", progress=False)
    c = sim.simulate(lib, sc, "backstepping", progress=False)
    scale = np.max(np.abs(b.log), axis=0) + 1e-12
    assert np.max(np.abs(a.log - b.log) / scale) < 1e-9
    assert np.max(np.abs(c.log - b.log) / scale) > 1e-4        # the gain does change the run
    x = np.concatenate([[0.01, -0.02, 0.1, -0.1], [3e5, 2e5, 4e5, 5e5], [300.0] * 4, [0.0, 0.0]])
    Uv = np.array([2.0, 5.3, 7.0, 9.9])
    p = params.pack({"valve_gain": g})
    assert_close(lib.valve_flow(U=Uv, P=x[4:8], valve_map=scaled), lib.valve_flow(U=Uv, P=x[4:8], p=p),
                 rtol=1e-14, scale=1e-3, what="valve_flow")


# ----------------------------------------------------------------------------- bad maps

def _modified(tmp_path, change):
    U, P, Q = (np.array(a, dtype=float) for a in _default())
    U, P, Q = change(U, P, Q)
    path = tmp_path / "bad.csv"
    vm_file.write(path, U, P, Q, ["bad map"])
    return path


def _set(a, idx, v):
    a[idx] = v
    return a


BAD = {   # change -> the message (value and bound named)
    "too_many_voltages": (lambda U, P, Q: (np.linspace(0, 10, valve_data.U_MAX + 1), P,
                                           np.repeat(Q[:, :1], valve_data.U_MAX + 1, 1)
                                           + np.linspace(0, 1e-3, valve_data.U_MAX + 1)),
                          rf"{valve_data.U_MAX + 1} voltages, must be 2 to {valve_data.U_MAX}"),
    "too_many_pressures": (lambda U, P, Q: (U, np.linspace(1e5, 7e5, valve_data.P_MAX + 1),
                                            np.repeat(Q[60:61], valve_data.P_MAX + 1, 0)),
                           rf"{valve_data.P_MAX + 1} pressures, must be 2 to {valve_data.P_MAX}"),
    "pressure_in_bar": (lambda U, P, Q: (U, P / 1e5, Q), r"pressure 1 Pa is below the bound 10000 Pa"),
    "pressure_in_MPa_fraction": (lambda U, P, Q: (U, P / 1e6 + 0.0125, Q), r"pressure 0.1125 Pa is below the bound"),
    "pressure_too_high": (lambda U, P, Q: (U, P * 10, Q), r"pressure 7e\+06 Pa is above the bound 2e\+06 Pa"),
    "flow_in_g_per_s": (lambda U, P, Q: (U, P, Q * 1e3), r"beyond \+/-0.1 kg/s"),
    "not_monotone": (lambda U, P, Q: (U, P, _set(Q, (30, 120), Q[30, 119])),
                     r"flow not strictly increasing in voltage at P = 250000 Pa: .* at 5.95 V, .* at 6 V"),
    "voltage_span": (lambda U, P, Q: (U[:-20], P, Q[:, :-20]), r"voltage grid 0-9 V must span 0-10 V"),
    "no_fill_row": (lambda U, P, Q: (U, P[-2:], Q[-2:]), r"1 pressure rows where the valve can both fill"),
    "nan": (lambda U, P, Q: (U, P, _set(Q, (5, 5), np.nan)), r":\d+: non-finite value"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_map_file_is_refused_with_the_value_and_the_bound(tmp_path, case):
    change, pattern = BAD[case]
    path = _modified(tmp_path, change)
    with pytest.raises(valve_maps.ValveMapError, match=pattern) as exc:
        valve_maps.load(path)
    msg = str(exc.value)
    assert str(path) in msg and "\n" not in msg


def test_bad_map_on_the_command_line_is_one_line(tmp_path, capsys):
    path = _modified(tmp_path, BAD["flow_in_g_per_s"][0])
    status = run.main(["--generated", "--scenario", "disturbance", "--quiet", "--no-figures", "--out",
                       str(tmp_path / "out"), "--plant-valve-map", str(path)])
    err = capsys.readouterr().err
    assert status == 2
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err
    assert "valves.plant" in err and str(path) in err and "0.1 kg/s" in err
    status = run.main(["--generated", "--scenario", "disturbance", "--quiet", "--out", str(tmp_path / "out"),
                       "--ctl-valve-map", str(tmp_path / "missing.csv")])
    err = capsys.readouterr().err
    assert status == 2 and "valves.controller" in err and "missing.csv" in err and err.count("\n") == 1


def test_bad_packed_vector_is_refused_before_any_c_call(lib):
    bad = valve_maps.default().vector.copy()
    bad[valve_data.HEADER["n_U"]] = valve_data.U_MAX + 7
    with pytest.raises(ValueError, match=rf"n_U = {valve_data.U_MAX + 7}, must be an integer 2 to {valve_data.U_MAX}"):
        lib.valve_flow(U=[5.0] * 4, P=[2e5] * 4, valve_map=bad)
    with pytest.raises(ValueError, match=r"shape \(10,\)"):
        lib.valve_voltage(q_m=[0.0] * 4, P=[2e5] * 4, valve_map=np.zeros(10))
    x = np.zeros(L.STATE.size)
    x[L.STATE["P"]], x[L.STATE["T"]] = 1e5, 298.0
    with pytest.raises(loader.DriverError, match="version 0"):
        lib.driver.plant_advance(1, 1e-4, params.defaults(), x, np.full(4, 5.0), np.zeros(2),
                                 map_plant=np.zeros(bad.size))


def test_c_driver_refuses_an_unusable_map(lib):
    """birthsim_vmap_check in the driver: a C caller that skips the Python checks gets BAD_ARGS."""
    x = np.zeros(L.STATE.size)
    x[L.STATE["P"]], x[L.STATE["T"]] = 1e5, 298.0
    D = ctypes.POINTER(ctypes.c_double)
    p, U, F = params.defaults(), np.full(4, 5.0), np.zeros(2)
    ptr = lambda a: a.ctypes.data_as(D)  # noqa: E731
    bad = np.zeros(valve_data.N)
    assert lib.driver.cdll.birthsim_plant_advance(1, 1e-4, ptr(p), ptr(bad), ptr(x), ptr(U), ptr(F)) == 3
    good = np.array(valve_maps.default().vector)
    assert lib.driver.cdll.birthsim_plant_advance(1, 1e-4, ptr(p), ptr(good), ptr(x), ptr(U), ptr(F)) == 0


# ----------------------------------------------------------------------------- generated/ untouched

def _tree_digest(folder: Path) -> dict:
    return {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in sorted(folder.iterdir()) if f.is_file()}


def test_a_user_map_changes_nothing_generated(lib, tmp_path, user_maps):
    before, libs = _tree_digest(GENERATED), sorted((REPO / "build" / "lib").glob("*.so"))
    out = tmp_path / "run"
    status = run.main(["--generated", "--scenario", "disturbance", "--controller", "backstepping", "--quiet",
                       "--no-figures", "--out", str(out), "--plant-valve-map", str(user_maps["coarse"].path),
                       "--ctl-valve-map", str(user_maps["nonuniform"].path), *sum((["--set", s] for s in SHORT), [])])
    assert status == 0
    assert _tree_digest(GENERATED) == before
    assert sorted((REPO / "build" / "lib").glob("*.so")) == libs
    entry = json.loads((out / "summary.json").read_text())["scenarios"]["disturbance"]["backstepping"]
    assert entry["valve_maps"]["plant"]["sha256"] == user_maps["coarse"].sha256
    assert entry["valve_maps"]["controller"]["sha256"] == user_maps["nonuniform"].sha256
    assert entry["valve_maps"]["plant"]["voltages"] == 51
    with np.load(out / "disturbance_backstepping.npz") as z:
        meta = json.loads(str(z["meta"]))
    assert meta["valve_maps"]["controller"]["sha256"] == user_maps["nonuniform"].sha256


def test_generated_c_holds_no_map():
    """The map left the generated code: no interpolation constants, a fraction of the old size."""
    text = (GENERATED / "birthsim_gen.c").read_text()
    assert "casadi_interpn" not in text and "birthsim_vmap_forward" in text
    assert len(text) < 1.0e6, len(text)          # 2.10 MB with the map compiled in
    manifest = json.loads((GENERATED / "manifest.json").read_text())
    assert manifest["valve_map"]["size"] == valve_data.N and "file" not in manifest["valve_map"]


# ----------------------------------------------------------------------------- scenarios, sweeps, plot

def test_scenario_valves_are_relative_to_the_scenario_file(tmp_path, user_maps):
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "rig.csv").write_bytes(user_maps["coarse"].path.read_bytes())
    f = tmp_path / "my.toml"
    f.write_text('[scenario]\nname = "my"\nduration = 0.3\nsettle = 0.1\n[valves]\nplant = "maps/rig.csv"\n')
    sc = scenario.load(f)
    assert sc.valve_map("plant").path == (tmp_path / "maps" / "rig.csv").resolve()
    assert sc.valve_map("plant").sha256 == user_maps["coarse"].sha256
    assert sc.valve_map("controller").is_default
    f.write_text('[scenario]\nname = "my"\n[valves]\ncontroller = "maps/none.csv"\n')
    with pytest.raises(scenario.ScenarioSettingError, match=r"valves.controller: .*maps/none.csv: cannot read"):
        scenario.load(f)


def test_a_sweep_grids_the_valve_maps(user_maps):
    data = {"sweep": {"name": "maps", "scenario": "disturbance", "controllers": ["backstepping"],
                      "set": ["duration=0.3", "settle=0.1", "force.n_periods=0"]},
            "grid": {"plant_map": {"set": ["valves.plant"],
                                   "values": ["", str(user_maps["scaled"].path), str(user_maps["coarse"].path)]}}}
    tasks = sweep_spec.expand(sweep_spec.parse(data, "<test>"))
    assert len({t["id"] for t in tasks}) == 3
    rows = [worker.run_task(t, keep_result=True) for t in tasks]
    assert [r["status"] for r in rows] == ["ok"] * 3
    shas = [r["result"].valve_maps["plant"]["sha256"] for r in rows]
    assert shas == [valve_maps.default().sha256, user_maps["scaled"].sha256, user_maps["coarse"].sha256]
    assert not np.array_equal(rows[0]["result"].log, rows[1]["result"].log)


@pytest.mark.parametrize("suffix", [".png", ".svg"])
def test_valve_plot_draws_fig5_and_the_inverse(tmp_path, user_maps, suffix):
    out = tmp_path / f"map{suffix}"
    res = subprocess.run([sys.executable, "-m", "birthsim.valve", "plot", str(user_maps["nonuniform"].path),
                          "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert out.stat().st_size > 10_000 and "Traceback" not in res.stderr


def test_valve_check_cli_refuses_a_bad_map_in_one_line(tmp_path):
    path = _modified(tmp_path, BAD["pressure_in_bar"][0])
    res = subprocess.run([sys.executable, "-m", "birthsim.valve", "check", str(path)], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "below the bound 10000 Pa" in res.stderr
