"""Valve maps of the real-time side (issue 22 item 7): ``python -m birthsim.loop --ctl-valve-map``
(the controller's map, both engines) and ``python -m birthsim.rig --plant-valve-map`` (the
simulated plant's; also the loop's ``sim`` backend), each recorded in its log and report.

Outcomes: another plant map changes what the rig's plant does under the same set-points;
another controller map changes the controller's voltages (the sim backend on the virtual
clock); the C engine's setup stream carries the map; file and content hash in the logs; a
bad path is one line, exit status 2.
"""
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from birthsim import valve_maps
from birthsim.rt import control_loop, engine_c, rig_server, ticklog
from birthsim.rt.config import RigConfig
from birthsim.rt.rigsim import ForceSchedule
from birthsim.rt.safety import RUN
from birthsim_codegen import valve_map as vm_file

PY = sys.executable


@pytest.fixture(scope="module")
def scaled(tmp_path_factory):
    """The synthesized map with every flow x 0.6 (a smaller valve), as a file."""
    U, P, Q = vm_file.read(vm_file.DEFAULT_MAP)
    path = tmp_path_factory.mktemp("maps") / "scaled.csv"
    vm_file.write(path, U, P, 0.6 * Q, ["the synthesized map, flows x 0.6"])
    return valve_maps.load(path)


def _pressures_after(lib, vmap, U=(8.0, 2.0, 5.0, 5.0), ticks=50):
    srv = rig_server.RigServer(lib, RigConfig(), ForceSchedule.parse("none"), 0, valve_map=vmap)
    try:
        srv.sim.advance(np.array(U), ticks)
        return srv.sim.x[slice(*_P_SLICE)].copy()
    finally:
        srv.sock.close()


def _p_slice():
    from birthsim_models import layout as L
    s = L.STATE["P"]
    return s.start, s.stop


_P_SLICE = _p_slice()


def test_another_plant_map_changes_the_rigs_plant(lib, scaled):
    default = _pressures_after(lib, None)
    other = _pressures_after(lib, scaled)
    assert np.all(np.isfinite(other))
    # chamber p1 (8 V) fills more slowly through the smaller valve (n1, at 2 V, vents while the piston compresses it)
    assert other[0] < default[0]


def test_the_rig_records_its_plant_map(tmp_path, scaled):
    pf = tmp_path / "rig.port"
    p = subprocess.Popen([PY, "-m", "birthsim.rig", "--port", "0", "--port-file", str(pf), "--rt-priority", "0",
                          "--session-file", str(tmp_path / "rig.session"), "--log", str(tmp_path / "rig"),
                          "--plant-valve-map", str(scaled.path)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        t_end = time.monotonic() + 60
        while not (pf.exists() and pf.read_text().strip()) and p.poll() is None and time.monotonic() < t_end:
            time.sleep(0.05)
        assert p.poll() is None
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=60) == 0
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(timeout=10)
    rep = ticklog.read_report(tmp_path / "rig")
    for rec in (ticklog.read_meta(tmp_path / "rig")["meta"]["valve_maps"], rep["valve_maps"]):
        assert rec["plant"]["sha256"] == scaled.sha256 and rec["plant"]["file"] == scaled.name


def _sim_loop(tmp, name, *args):
    rc = control_loop.main(["--backend", "sim", "--virtual-clock", "--duration", "1.0", "--command-port", "-1",
                            "--log", str(tmp / name), *args])
    assert rc == 0
    return ticklog.read(tmp / name), ticklog.read_report(tmp / name), ticklog.read_meta(tmp / name)["meta"]


def test_the_loops_maps_change_its_controller_and_are_recorded(tmp_path, scaled):
    base, _, _ = _sim_loop(tmp_path, "default")
    ctl, rep, head = _sim_loop(tmp_path, "ctl", "--ctl-valve-map", str(scaled.path))
    _, rep_p, head_p = _sim_loop(tmp_path, "plant", "--plant-valve-map", str(scaled.path))
    for rec in (head["valve_maps"], rep["valve_maps"]):
        assert rec["controller"]["sha256"] == scaled.sha256 and rec["controller"]["file"] == scaled.name
        assert rec["plant"]["sha256"] == valve_maps.default().sha256
    for rec in (head_p["valve_maps"], rep_p["valve_maps"]):
        assert rec["plant"]["sha256"] == scaled.sha256 and rec["controller"]["sha256"] == valve_maps.default().sha256
    # the controller inverts the smaller valve: it asks for larger openings for the same flows
    run = (base["state"] == RUN) & (ctl["state"] == RUN)
    assert run.sum() > 100
    dev_default = np.abs(base["U_p1"][run] - 5.0).mean()
    dev_ctl = np.abs(ctl["U_p1"][run] - 5.0).mean()
    assert dev_ctl > dev_default


def test_the_c_engine_receives_the_controllers_map_in_its_setup(lib, scaled):
    from birthsim.rt.config import LoopConfig
    from birthsim.rt.tick import pack_cfg
    from birthsim import sensing
    cfg = LoopConfig()
    sense = sensing.pack(sensing.PressureSensor(), sensing.Tracker(), cfg.estimator)
    tick_cfg = pack_cfg(cfg, lib)
    p = np.zeros(lib.driver.n_params)
    cols = np.zeros(2)
    vec = lib.driver.valve_map("map_ctl", scaled)
    data = np.frombuffer(engine_c.setup_bytes(cfg, 1.0, bytes(32), tick_cfg, sense, p, vec, cols), "<f8")
    n_head = 12
    at = n_head + 32 + tick_cfg.size + sense.size + p.size
    assert data[n_head - 2] == vec.size and np.array_equal(data[at:at + vec.size], vec)
    assert not np.array_equal(vec, lib.driver.valve_map("map_ctl", None))


@pytest.mark.parametrize("argv", [
    ["-m", "birthsim.loop", "--backend", "sim", "--virtual-clock", "--duration", "0.1", "--ctl-valve-map"],
    ["-m", "birthsim.loop", "--engine", "c", "--rig", "127.0.0.1:9", "--duration", "0.1", "--ctl-valve-map"],
    ["-m", "birthsim.loop", "--backend", "sim", "--virtual-clock", "--duration", "0.1", "--plant-valve-map"],
    ["-m", "birthsim.rig", "--port", "0", "--duration", "0.1", "--plant-valve-map"],
], ids=["loop-ctl", "loop-c-ctl", "loop-sim-plant", "rig-plant"])
def test_a_bad_map_path_is_one_line(tmp_path, argv):
    missing = tmp_path / "no_such_map.csv"
    res = subprocess.run([PY, *argv, str(missing), "--command-port", "-1"] if "birthsim.loop" in argv else
                         [PY, *argv, str(missing)], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and str(missing) in lines[0] and lines[0].startswith("error:"), res.stderr
