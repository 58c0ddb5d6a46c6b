"""``birthsim-rt --driver NAME``: the rig I/O drivers compiled into the C loop (``birthsim_rt_drivers.c``), chosen
at start-up, through ``python -m birthsim.loop --engine c --driver NAME``.

- ``udp`` (the default): the UDP v2 link to ``python -m birthsim.rig``;
- ``example-daq``: the worked example's DAQ driver (``examples/rig_driver/my_daq.c``) on its simulated board,
  the board's world from ``export_setup.py``'s file (``--driver-arg``);
- an unknown name is refused in one line naming the known ones, by the program and by the loop.

Short real-time runs; outcomes only (armed, commanded, stopped cleanly, nothing lost), no timing.
"""
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import birthsim
from birthsim.rt import engine_c, ticklog
from birthsim.rt.command import request

from test_loop_rig import PY, _stderr, _wait_file, loop_cmd, start_rig, stop

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "rig_driver"
WAIT = 30.0             # s: a bound on a stuck test, not a timing asserted


@pytest.fixture(scope="module")
def board_setup(tmp_path_factory):
    out = tmp_path_factory.mktemp("daq") / "setup.bin"
    subprocess.run([sys.executable, str(EXAMPLE / "export_setup.py"), str(out), "--forces",
                    "plateaus:F=50,period=4,n=1,start=2", "--duration", "10"], check=True, capture_output=True,
                   timeout=120)
    return out


def test_the_program_lists_its_drivers_and_refuses_an_unknown_one_in_one_line():
    lib = birthsim.load()
    prog = engine_c.program_path(lib)
    assert engine_c.describe(prog, lib)["drivers"] == ["udp", "example-daq"]
    res = subprocess.run([str(prog), "--driver", "nosuch", "--ctl-fd", "0"], capture_output=True, text=True,
                         timeout=60, stdin=subprocess.DEVNULL)
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert "--driver nosuch: unknown driver; this build has udp, example-daq" in res.stderr
    res = subprocess.run([PY, "-m", "birthsim.loop", "--engine", "c", "--driver", "nosuch", "--command-port", "-1",
                          "--duration", "1"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and res.stderr.strip().count("\n") == 0, res.stderr
    assert "--driver 'nosuch': unknown driver; birthsim-rt has udp, example-daq" in res.stderr
    for args, why in ((["--driver", "udp"], "they need --engine c"),
                      (["--engine", "c", "--driver", "udp", "--driver-arg", "x"], "the udp driver takes none")):
        res = subprocess.run([PY, "-m", "birthsim.loop", *args, "--command-port", "-1", "--duration", "1"],
                             capture_output=True, text=True, timeout=60)
        assert res.returncode == 2 and why in res.stderr and res.stderr.strip().count("\n") == 0, res.stderr


def test_example_daq_driver_is_refused_without_its_setup(tmp_path):
    # the program's one line, then the loop's (the program exited before its first tick); nothing runs
    for arg, why in ((None, "--driver example-daq needs --driver-arg FILE"),
                     ("/dev/zero", "--driver-arg /dev/zero: not a regular file"),
                     (str(tmp_path / "none.bin"), "not a regular file")):
        cmd = [PY, "-m", "birthsim.loop", "--engine", "c", "--driver", "example-daq", "--command-port", "-1",
               "--duration", "1", "--log", str(tmp_path / "log"), *(["--driver-arg", arg] if arg else [])]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        assert res.returncode != 0 and why in res.stderr and "Traceback" not in res.stderr, res.stderr
        assert "before its first tick" in res.stderr
        for f in tmp_path.glob("log*"):
            f.unlink()


def test_loop_runs_the_example_daq_driver_on_its_simulated_board(tmp_path, procs, board_setup):
    pf = tmp_path / "loop.port"
    loop = subprocess.Popen([PY, "-m", "birthsim.loop", "--engine", "c", "--driver", "example-daq", "--driver-arg",
                             str(board_setup), "--command-port", "0", "--port-file", str(pf), "--log",
                             str(tmp_path / "loop"), "--set", "auto_recover=0.1"],
                            stderr=open(tmp_path / "loop.stderr", "w"), stdout=subprocess.DEVNULL)
    procs.append(loop)
    cport = json.loads(_wait_file(pf, loop))["command_port"]
    t_end = time.monotonic() + WAIT
    while request(cport, {"cmd": "status"}, port_file=pf, timeout=10)["state"] != "run":
        assert time.monotonic() < t_end and loop.poll() is None, _stderr(tmp_path, "loop")[-3000:]
        time.sleep(0.05)
    good = request(cport, {"cmd": "set", "K_clx": 2000.0, "id": 7}, port_file=pf, timeout=10)
    assert good["ok"] and good["id"] == 7 and good["applied"]["K_clx"] == 2000.0, good
    time.sleep(0.3)
    assert request(cport, {"cmd": "stop"}, port_file=pf, timeout=10)["ok"]
    assert loop.wait(timeout=WAIT) == 0, _stderr(tmp_path, "loop")[-3000:]
    rep = ticklog.read_report(tmp_path / "loop")
    assert rep["driver"] == "example-daq" and rep.get("io") == "my_daq" and rep["exit_status"] == 0, json.dumps(rep)
    assert rep["stop_reason"] == "stop command" and rep["final_state"] == "stop"
    assert rep["state_ticks"]["run"] > 0 and rep["messages_lost"] == 0
    assert rep["rx_tx"]["rx"] > 0 and rep["rx_tx"]["tx"] > 0          # the board's scans read, set-points written
    meta = ticklog.read_meta(tmp_path / "loop")["meta"]
    assert meta["driver"] == "example-daq" and meta["rig"]["driver_arg"] == str(board_setup)
    L = ticklog.read(tmp_path / "loop")
    i = int(np.searchsorted(L["k"], good["k"]))
    assert np.all(L["K_clx"][:i] == 1500.0) and np.all(L["K_clx"][i:] == 2000.0)   # from the tick that applied it
    run = L["state"] == 1
    assert np.all(np.isfinite(L["x_m"][run])) and np.all(np.isfinite(L["y_m"][run]))   # the board's tracker
    assert np.all(L["U_p1"][~run] == 5.0)                                            # the safe state outside RUN
    ev = [e for e in ticklog.read_events(tmp_path / "loop")]
    assert ev[0]["event"] == "start" and ev[0]["rig"]["driver"] == "example-daq" and ev[-1]["event"] == "exit"


def test_loop_runs_the_udp_driver_by_name(tmp_path, procs):
    rig, port = start_rig(tmp_path)
    procs.append(rig)
    res = subprocess.run(loop_cmd(tmp_path, port, "--engine", "c", "--driver", "udp", "--command-port", "0",
                                  "--duration", "1.5", "--set", "auto_recover=0.1"),
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr[-3000:]
    assert stop(rig, signal.SIGTERM) == 0
    rep = ticklog.read_report(tmp_path / "loop")
    assert rep["driver"] == "udp" and rep["io"] == "udp" and rep["final_state"] == "stop"
    assert rep["rx_tx"]["rx"] > 0 and rep["messages_lost"] == 0
    assert ticklog.read_meta(tmp_path / "loop")["meta"]["rig"]["backend"] == "udp"
