"""The FMUs of ``make fmu`` (docs/fmu.md) under FMPy: valid, and the native simulator in closed loop.

Each check runs on the FMI 2.0 and, where it says so, the FMI 3.0 builds:

- both FMUs pass FMPy's validation (schema, names, units, ModelStructure, start values);
- their modelDescription is the tables' (models/params.py units, bounds, starts; the layouts);
- the two FMUs in closed loop under a Python master (FMPy's low-level FMU2Slave/FMU3Slave, U and meas
  exchanged every control period, ref/sched/fext rows from the native run's own inputs)
  give the native simulator's state trajectory, controller outputs, tracking errors
  (Fig. 8 scenario, 7.1) and Table 4 (disturbance scenario 7.2, the whole 60 s: about
  60 000 periods, a few seconds) to 1e-6 relative, for each controller of the table;
- another valve map through the String parameter valve_map_file gives the native run with
  that map;
- bad calls return fmi2Error with a logger message naming the value and the bound.

FMPy is a test dependency (pyproject.toml, extra ``test``): without it these tests skip
locally and fail in CI (``CI`` set).
"""
from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from birthsim import metrics, scenario, sim, valve_maps
from birthsim_codegen import fmu as fmu_gen
from birthsim_codegen.fmu import build as fmu_build
from birthsim_codegen import valve_map as map_file
from birthsim_models import controller_table, params
from birthsim_models import layout as L

REPO = Path(__file__).resolve().parents[1]
RTOL = 1e-6          # the closed-loop equality: relative, with the same steps

try:
    import fmpy
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
    from fmpy.fmi3 import FMU3Slave
    from fmpy.validation import validate_fmu
except ImportError:           # pragma: no cover - the CI has it (pyproject test extra)
    fmpy = None

if fmpy is None:
    if os.environ.get("CI"):
        raise RuntimeError("FMPy is not installed but CI is set: pip install -e '.[test]' (pyproject.toml)")
    pytest.skip("FMPy not installed (pip install -e '.[test]')", allow_module_level=True)


VERSIONS = fmu_gen.FMI_VERSIONS


@pytest.fixture(scope="module")
def built() -> dict[str, dict[str, Path]]:
    """The FMUs as ``make fmu`` builds them (it rebuilds nothing when they are up to date), by FMI version."""
    subprocess.run(["make", "-s", "fmu"], cwd=REPO, check=True)
    out = {v: {n: fmu_build.fmu_path(n, v) for n in fmu_gen.FMUS} for v in VERSIONS}
    for paths in out.values():
        for p in paths.values():
            assert p.is_file(), p
    return out


@pytest.fixture
def fmus(built) -> dict[str, Path]:
    """The FMI 2.0 FMUs."""
    return built["2.0"]


class Logger:
    """FMPy callbacks that keep the FMU's log messages (status, text)."""

    def __init__(self):
        self.messages: list[tuple[int, str]] = []
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(fmpy.calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(fmpy.free)
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(ctypes.byref(self.callbacks))

    def _log(self, env, name, status, category, message):
        self.messages.append((status, message.decode()))

    def log3(self, env, status, category, message):
        self.messages.append((status, message.decode()))

    def text(self) -> str:
        return "\n".join(m for _, m in self.messages)


class Slave:
    """One FMU instance through FMPy's FMU2Slave or FMU3Slave (by the description's version), variables by name."""

    def __init__(self, path: Path, name: str, tmp: Path):
        self.md = read_model_description(str(path))
        self.v3 = self.md.fmiVersion == "3.0"
        self.dir = extract(str(path), unzipdir=str(tmp / f"{name}{'3' if self.v3 else '2'}"))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.log = Logger()
        kw = dict(guid=self.md.guid, unzipDirectory=self.dir, modelIdentifier=self.md.coSimulation.modelIdentifier,
                  instanceName=name)
        if self.v3:
            self.fmu = FMU3Slave(**kw)
            self.fmu.instantiate(logMessage=self.log.log3)
            self.setReal, self.getReal = self.fmu.setFloat64, self.fmu.getFloat64
            self.setInteger, self.setString = self.fmu.setInt32, self.fmu.setString
        else:
            self.fmu = FMU2Slave(**kw)
            self.fmu.instantiate(callbacks=self.log.callbacks)
            self.fmu.setupExperiment(startTime=0.0)
            self.setReal, self.getReal = self.fmu.setReal, self.fmu.getReal
            self.setInteger, self.setString = self.fmu.setInteger, self.fmu.setString

    def enter(self):
        if self.v3:
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            self.fmu.enterInitializationMode()

    def refs(self, names) -> list[int]:
        return [self.vr[n] for n in names]

    def set(self, names, values):
        self.setReal(self.refs(names), [float(v) for v in values])

    def get(self, names) -> np.ndarray:
        return np.array(self.getReal(self.refs(names)))

    def step(self, t, h):
        self.fmu.doStep(t, h)

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


CTL_OUT = {"U": L.VOLTAGES, "z": L.Z, "u_AT": L.U_AT, "q_req": L.QREQ, "q_sat": L.QSAT, "gains": L.GAINS,
           "xi": L.XI, "F_hat": L.F_HAT, "aw": L.AW}      # the controller FMU's outputs, in its order


def fmu_closed_loop(fmus, tmp: Path, res: sim.Result, map_file_plant: str = "", map_file_ctl: str = "") -> sim.Result:
    """The native run ``res`` again with the two FMUs under a Python master.

    Per control period: the plant's outputs (meas; and the rest of the state, to log it)
    -> the controller's inputs with that period's ref and sched rows -> its outputs U ->
    the plant's inputs with that period's fext row -> doStep of both by the control period
    (dt_plant n_sub, the native run's Tc).  Returns a :class:`birthsim.sim.Result` with
    the log in the native layout (state at the start of each period, the controller's
    outputs), the end-effector position from the plant FMU's outputs x_c, y_c.
    """
    sc, inp = res.scenario, res.inputs
    plant, ctl = Slave(fmus["birthsim_plant"], "plant", tmp), Slave(fmus["birthsim_controller"], "controller", tmp)
    try:
        for s in (plant, ctl):
            s.enter()
        plant.set([f"p.{n}" for n in params.NAMES], sc.p_plant())
        plant.set(["dt_plant", "init.x_c", "init.y_c", "init.P", "init.T"],
                  [sc.dt_plant, sc.initial.x_c, sc.initial.y_c, sc.initial.P, sc.initial.T])
        ctl.set([f"p.{n}" for n in params.NAMES], sc.p_ctl())
        ctl.setInteger([ctl.vr["controller"]], [controller_table.NAMES.index(res.controller)])
        if map_file_plant:
            plant.setString([plant.vr["valve_map_file"]], [map_file_plant])
        if map_file_ctl:
            ctl.setString([ctl.vr["valve_map_file"]], [map_file_ctl])
        for s in (plant, ctl):
            s.fmu.exitInitializationMode()
        n = inp.t.size
        log = np.zeros((n, L.LOG.size))
        pos = np.zeros((n, 2))
        vx, vpos = plant.refs(L.STATE.names), plant.refs(("x_c", "y_c"))
        vmeas, vref, vsched = ctl.refs(L.MEAS.names), ctl.refs(L.REF.names), ctl.refs(L.SCHED.names)
        vout = ctl.refs([nm for lay in CTL_OUT.values() for nm in lay.names])
        vU, vF = plant.refs(L.VOLTAGES.names), plant.refs(L.FORCE.names)
        tc = sc.dt_plant * sc.n_sub          # birthsim_simulate's Tc = h n_sub
        t = 0.0
        getp, getc, setc, setp = plant.getReal, ctl.getReal, ctl.setReal, plant.setReal
        for k in range(n):
            x = np.array(getp(vx))
            pos[k] = getp(vpos)
            meas = x[L.STATE[L.MEAS.names]]
            setc(vmeas, list(meas))
            setc(vref, list(inp.ref[k]))
            setc(vsched, list(inp.sched[k]))
            out = np.array(getc(vout))
            setp(vU, list(out[:L.VOLTAGES.size]))      # CTL_OUT starts with U
            setp(vF, list(inp.fext[k]))
            plant.step(t, tc)
            ctl.step(t, tc)
            t += tc
            log[k, L.LOG["x"]], log[k, L.LOG["meas"]] = x, meas
            j = 0
            for block, lay in CTL_OUT.items():
                log[k, L.LOG[block]] = out[j:j + lay.size]
                j += lay.size
        x_final = np.array(getp(vx))
    finally:
        plant.close()
        ctl.close()
    return sim.Result(res.controller, sc, inp, log, res.columns, pos, x_final, 0.0)


def assert_rel(actual, desired, what, rtol=RTOL):
    """|a - d| <= rtol |d| per column, with a floor of rtol times the column's largest magnitude."""
    a, d = np.asarray(actual, float), np.asarray(desired, float)
    assert a.shape == d.shape, what
    scale = np.max(np.abs(d), axis=0) if d.ndim > 1 else np.max(np.abs(d))
    err = np.abs(a - d)
    bad = err > rtol * (np.abs(d) + scale) + 1e-300
    assert not bad.any(), f"{what}: {int(bad.sum())} entries differ beyond {rtol:g}; largest error {err.max():.3g}"


# --------------------------------------------------------------------------- validation, description

@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("name", fmu_gen.FMUS)
def test_fmpy_validation_reports_nothing(built, name, version):
    assert validate_fmu(str(built[version][name])) == []


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("name", fmu_gen.FMUS)
def test_description_is_the_tables(built, name, version):
    md = read_model_description(str(built[version][name]))
    assert md.fmiVersion == version and md.coSimulation is not None
    by = {v.name: v for v in md.modelVariables}
    units = {u.name: u for u in md.unitDefinitions}
    for q in params.PARAMS:        # every entry of the table, its unit, start and bounds
        v = by[f"p.{q.name}"]
        assert (v.causality, v.variability, v.type) == ("parameter", "fixed", "Float64" if version == "3.0" else "Real")
        assert float(v.start) == q.default and float(v.min) == q.lo and float(v.max) == q.hi, q.name
        assert (v.unit or "-") == q.unit, q.name
    ins = [v.name for v in md.modelVariables if v.causality == "input"]
    outs = [v.name for v in md.modelVariables if v.causality == "output"]
    if name == "birthsim_plant":
        assert ins == [*L.VOLTAGES.names, *L.FORCE.names]
        assert outs == [*L.MEAS.names, "x_c", "y_c"]
        assert all(not u.dependencies for u in md.outputs)            # no feedthrough: the loop is well posed
    else:
        assert ins == [*L.MEAS.names, *L.REF.names, *L.SCHED.names]
        assert outs == [nm for lay in CTL_OUT.values() for nm in lay.names]
        deps = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
        assert all(deps[n] == set(ins) for n in outs if n not in L.XI.names)     # the law: direct feedthrough
        assert all(deps[n] == set() for n in L.XI.names)                           # the integrators: none
        c = by["controller"]
        assert (int(c.min), int(c.max)) == (0, len(controller_table.CONTROLLERS) - 1)
    # a unit's base exponents: N = kg m s^-2, N s/m = kg s^-1, J/(kg K) = m^2 s^-2 K^-1
    assert fmu_gen.si_exponents("N s/m") == {"kg": 1, "s": -1}
    assert fmu_gen.si_exponents("J/(kg K)") == {"m": 2, "s": -2, "K": -1}
    assert fmu_gen.si_exponents("N/(m*s)") == {"kg": 1, "s": -3}
    bu = units["Pa"].baseUnit
    assert (bu.kg, bu.m, bu.s) == (1, -1, -2)


def test_settings_are_the_scenarios():
    """The FMU settings' defaults and bounds are the scenario schema's (src/birthsim/scenario.py)."""
    S = fmu_gen.SETTINGS
    assert (S["dt_plant"].lo, S["dt_plant"].hi) == scenario.DT_PLANT
    for key in ("x_c", "y_c"):
        assert (S[f"init.{key}"].lo, S[f"init.{key}"].hi) == scenario.POSITION
    assert (S["init.P"].lo, S["init.P"].hi) == scenario.INITIAL_P
    assert (S["init.T"].lo, S["init.T"].hi) == scenario.INITIAL_T
    tr = scenario.load("tracking")                    # the FMU starts where the tracking scenario does
    assert (S["init.x_c"].default, S["init.y_c"].default) == (tr.initial.x_c, tr.initial.y_c)
    assert (S["init.P"].default, S["init.T"].default, S["dt_plant"].default) == (tr.initial.P, tr.initial.T,
                                                                                  tr.dt_plant)


# --------------------------------------------------------------------------- closed loop

def _native(lib, name, sets, controller="backstepping", **kw):
    return sim.simulate(lib, scenario.load(name, sets), controller, progress=False, **kw)


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("controller", controller_table.NAMES)
def test_closed_loop_tracking_is_the_native_run(lib, built, tmp_path, controller, version):
    """Fig. 8's scenario (7.1), 3 s: the state, the controller's outputs and the tracking errors."""
    nat = _native(lib, "tracking", ["duration=3"], controller)
    fm = fmu_closed_loop(built[version], tmp_path, nat)
    for block in L.LOG.groups:
        assert_rel(fm.cols(block), nat.cols(block), f"{controller}: log block {block}")
    assert_rel(fm.pos, nat.pos, "end-effector position")
    assert_rel(fm.x_final, nat.x_final, "final state")
    a, d = metrics.tracking(lib, fm), metrics.tracking(lib, nat)
    for k in d:
        assert abs(a[k] - d[k]) <= RTOL * abs(d[k]), (k, a[k], d[k])


@pytest.mark.parametrize("version", VERSIONS)
def test_closed_loop_table4_is_the_native_run(lib, built, tmp_path, version):
    """Table 4 (disturbance scenario 7.2): the whole 60 s (6 periods, 18 plateaus)."""
    nat = _native(lib, "disturbance", [])
    fm = fmu_closed_loop(built[version], tmp_path, nat)
    assert_rel(fm.cols("x"), nat.cols("x"), "state trajectory")
    a, d = metrics.stiffness(fm), metrics.stiffness(nat)
    assert len(d) == 18 and len(a) == len(d)
    for ea, ed in zip(a, d, strict=True):
        for k, v in ed.items():
            if isinstance(v, float):
                assert abs(ea[k] - v) <= RTOL * abs(v), (ed["index"], k, ea[k], v)
            else:
                assert ea[k] == v, (ed["index"], k)


def test_valve_map_file_is_the_native_runs_map(lib, fmus, tmp_path):
    """Another map (the 6 bar supply) packed for valve_map_file: the native run with that map."""
    other = map_file.DEFAULT_MAP.with_name("mpye5_m5_010b_synthetic_Ps6bar.csv")
    packed = tmp_path / "ps6bar.txt"
    packed.write_text(fmu_gen.pack_map(other))
    nat = _native(lib, "disturbance", ["duration=2"], valve_plant=other, valve_ctl=other)
    default = _native(lib, "disturbance", ["duration=2"])
    assert not np.allclose(nat.cols("U"), default.cols("U"), rtol=1e-3)     # the map matters here
    fm = fmu_closed_loop(fmus, tmp_path, nat, str(packed), str(packed))
    assert_rel(fm.cols("x"), nat.cols("x"), "state with the 6 bar map")
    assert_rel(fm.cols("U"), nat.cols("U"), "voltages with the 6 bar map")
    # the packed default is the runtime's vector of the default map, value for value
    text = fmu_gen.pack_map(map_file.DEFAULT_MAP).splitlines()
    assert np.array_equal(np.array(text[1:], float), valve_maps.default().vector)


def test_step_not_a_whole_number_of_plant_steps(lib, fmus, tmp_path):
    """doStep(H) with H/dt_plant not whole: ceil(H/dt_plant) equal steps (birthsim_plant_advance)."""
    plant = Slave(fmus["birthsim_plant"], "plant", tmp_path)
    try:
        plant.enter()
        plant.set(["dt_plant"], [3e-4])
        plant.fmu.exitInitializationMode()
        x = plant.get(L.STATE.names)
        U, F = np.array([6.0, 4.0, 5.5, 4.5]), np.array([-10.0, 20.0])
        plant.set(L.VOLTAGES.names, U)
        plant.set(L.FORCE.names, F)
        plant.step(0.0, 1e-3)
        x_fmu = plant.get(L.STATE.names)
    finally:
        plant.close()
    assert lib.driver.plant_advance(4, 1e-3 / 4, params.defaults(), x, U, F) == 0
    assert_rel(x_fmu, x, "4 steps of 0.25 ms")


# --------------------------------------------------------------------------- bad input, bad calls

@pytest.fixture(params=VERSIONS)
def plant(built, tmp_path, request):
    s = Slave(built[request.param]["birthsim_plant"], "plant", tmp_path)
    yield s
    s.fmu.freeInstance()


def _refused(s: Slave, call, *args) -> str:
    with pytest.raises(FMICallException) as exc:
        call(*args)
    assert exc.value.status == 3        # fmi2Error
    return s.log.text()


def test_parameter_out_of_bounds_is_an_error_naming_value_and_bound(plant):
    msg = _refused(plant, plant.setReal, [plant.vr["p.M"]], [100.0])
    assert "p.M = 100 kg is outside its bounds [0.05, 50] kg" in msg


@pytest.mark.parametrize("name, value, text", [
    ("p.friction_lugre", 0.5, "p.friction_lugre = 0.5 is a switch"),
    ("p.P_atm", float("nan"), "p.P_atm = nan is not finite"),
    ("dt_plant", 1e-2, "dt_plant = 0.01 s is outside its bounds [1e-06, 0.001] s"),
    ("init.T", 500.0, "init.T = 500 K is outside its bounds [200, 400] K"),
    ("x_c", 0.3, "x_c is an output and cannot be set"),
])
def test_bad_values_are_errors(plant, name, value, text):
    assert text in _refused(plant, plant.setReal, [plant.vr[name]], [value])


def test_fixed_parameter_after_initialization_is_refused(plant):
    plant.enter()
    plant.fmu.exitInitializationMode()
    msg = _refused(plant, plant.setReal, [plant.vr["p.M"]], [2.5])
    assert "parameter p.M (variability fixed) cannot be set in step mode" in msg


def test_unknown_value_reference_is_an_error(plant):
    assert "no Real variable has value reference 100000" in _refused(plant, plant.getReal, [100000])


def test_step_before_initialization_is_an_error(plant):
    fn = "fmi3DoStep" if plant.v3 else "fmi2DoStep"
    assert f"{fn}: not allowed in instantiated" in _refused(plant, plant.step, 0.0, 1e-3)


def test_inconsistent_parameters_are_an_error(plant):
    plant.enter()
    plant.set(["p.S_n1"], [6e-4])            # rod side larger than the piston
    msg = _refused(plant, plant.fmu.exitInitializationMode)
    assert "p.S_n1 = 0.0006 m^2 must be smaller than p.S_p1 = 0.000491 m^2" in msg


def test_initial_pose_outside_workspace_is_an_error(plant):
    plant.enter()
    plant.set(["init.x_c"], [0.9])
    assert "is outside the workspace" in _refused(plant, plant.fmu.exitInitializationMode)


def test_wrong_communication_point_is_an_error(plant):
    plant.enter()
    plant.fmu.exitInitializationMode()
    plant.step(0.0, 1e-3)
    assert "is not the FMU's time" in _refused(plant, plant.step, 0.5, 1e-3)


def test_bad_valve_map_file_is_an_error(plant, tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text(f"{fmu_gen.MAP_MAGIC} 1 3 x\n1\n2\n")
    plant.enter()
    plant.setString([plant.vr["valve_map_file"]], [str(bad)])
    msg = _refused(plant, plant.fmu.exitInitializationMode)
    assert f"valve_map_file {bad}: version 1 with 3 values" in msg


@pytest.mark.parametrize("version", VERSIONS)
def test_controller_id_out_of_bounds_is_an_error(built, tmp_path, version):
    ctl = Slave(built[version]["birthsim_controller"], "controller", tmp_path)
    try:
        msg = _refused(ctl, ctl.setInteger, [ctl.vr["controller"]], [len(controller_table.CONTROLLERS)])
        n = len(controller_table.CONTROLLERS)
        assert f"parameter controller = {n} is outside its bounds [0, {n - 1}]" in msg
    finally:
        ctl.fmu.freeInstance()


def test_wrong_guid_is_refused(fmus, tmp_path):
    md = read_model_description(str(fmus["birthsim_plant"]))
    d = extract(str(fmus["birthsim_plant"]), unzipdir=str(tmp_path / "g"))
    log = Logger()
    f = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=d,
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="plant")
    with pytest.raises(Exception, match="Failed to instantiate"):
        f.instantiate(callbacks=log.callbacks)
    assert "does not match this binary's" in log.text()


@pytest.mark.parametrize("version", VERSIONS)
def test_sources_rebuild_the_binary(lib, built, tmp_path, version):
    """sources/ is enough: the C files the FMU lists (FMI 2.0: SourceFiles; 3.0: buildDescription.xml, as FMPy
    reads them), compiled with the FMI headers alone, give a controller with the same outputs."""
    fmus = built[version]
    nat = _native(lib, "tracking", ["duration=0.05", "settle=0.01"])
    rebuilt = tmp_path / "rebuilt"
    extract(str(fmus["birthsim_controller"]), unzipdir=str(rebuilt))
    md = read_model_description(str(rebuilt))
    files = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
    assert "fmu_controller.c" in files
    binaries = [p for p in (rebuilt / "binaries").rglob("*") if p.is_file()]
    assert len(binaries) == 1
    binaries[0].unlink()
    src = rebuilt / "sources"
    subprocess.run([os.environ.get("CC", "gcc"), "-std=c99", "-O2", "-fPIC", "-shared", "-I", str(src),
                    "-I", str(fmu_build.fmi_headers()), "-o", str(binaries[0]), *(str(src / f) for f in files), "-lm"],
                   check=True)
    fmu_file = tmp_path / "birthsim_controller.fmu"
    shutil.make_archive(str(fmu_file.with_suffix("")), "zip", rebuilt)
    fmu_file.with_suffix(".zip").rename(fmu_file)
    fm = fmu_closed_loop({**fmus, "birthsim_controller": fmu_file}, tmp_path, nat)
    assert_rel(fm.cols("U"), nat.cols("U"), "voltages of the rebuilt controller", rtol=1e-12)
    assert_rel(fm.cols("x"), nat.cols("x"), "state with the rebuilt controller", rtol=1e-12)
