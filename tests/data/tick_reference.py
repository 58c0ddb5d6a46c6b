"""Record the loop's outputs on fixed scenarios (in-process simulated rig, virtual clock): ``tick_reference.npz``.

The file in the repository was written by the loop implemented in Python (commit d440e78,
before the control tick moved to C), run against the library of today's sources;
``tests/test_tick.py`` runs the same scenarios on the current loop and compares.  The
library matters: when the kinematics became algebraic (one-ulp changes), the quantised
sensors of the ``commands`` scenario carried that into its closed loop by up to 6e-6 m, so
the file was recorded again (and once more when eq. (5) took its point-mass form,
``dynamics.forward_dynamics``: up to 2.1e-5 m there, at most 1e-15 m in the other two) with
the Python loop's modules of d440e78 (``rt/control_loop``, ``config``, ``estimator``, ``moves``,
``safety``) laid over a copy of today's package::

    cp -r src/birthsim /tmp/old/birthsim
    for f in control_loop config estimator moves safety; do
        git show d440e78:src/birthsim/rt/$f.py > /tmp/old/birthsim/rt/$f.py; done
    PYTHONPATH=/tmp/old python tests/data/tick_reference.py tests/data/tick_reference.npz
"""
import json
import re
import socket
import sys
import tempfile
from pathlib import Path

import numpy as np

import birthsim
from birthsim.rt import ticklog
from birthsim.rt.config import LoopConfig, RigConfig, override
from birthsim.rt.control_loop import ControlLoop
from birthsim.rt.rig_io import SimRig
from birthsim.rt.rigsim import ForceSchedule
from birthsim.rt.timing import VirtualClock
from birthsim_models import params

# name -> (loop settings, forces, duration s, {tick: command request})
SCENARIOS = {
    "commands": (["tare_samples=20"], "steps:1.0=-40,0;1.8=0,30", 2.4,
                 {700: {"cmd": "set", "K_clx": 2250.0}, 900: {"cmd": "ref", "x": 0.36, "duration": 0.4},
                  1000: {"cmd": "ref", "y": 0.0}, 1500: {"cmd": "set", "B_cl2": 40.0},
                  1600: {"cmd": "ref", "x": 5.0}, 1700: {"cmd": "safe"}, 1800: {"cmd": "reset"}}),
    # requests refused before the first arming (each reason of the tick, and of the shell's parsing)
    "refusals": (["ref_speed=1e-4"], "none", 0.3,
                 {10: {"cmd": "ref", "x": 0.36}, 12: {"cmd": "ref", "K_pneud1": 1e9},
                  14: {"cmd": "ref", "duration": 100}, 16: {"cmd": "set", "K_clxy": 100.0},
                  18: {"cmd": "set", "K_clx": -5.0}, 20: {"cmd": "status"},
                  22: {"cmd": "ref", "y": 0.5}, 24: {"cmd": "set", "K_clx": "stiff"}, 26: {"cmd": "ref", "x": [1]},
                  28: {"cmd": "reset"}, 30: {"cmd": "go"}, 32: {"cmd": "set"}, 34: {"cmd": "ref", "K_pneud2": -1},
                  36: {"cmd": "ref", "x": 0.3501, "duration": 2.0}, 100: {"cmd": "ref", "x": 0.35}}),
    # the tracker's samples (80 Hz, 5 ms latency) outlive tracker_timeout for 0.5 ms of every 12.5 ms:
    # tracker_stale faults, recovered after 5 ms, a new arming move each time; then a pressure limit
    "faults": (["controller=impedance", "tracker_timeout=0.017", "auto_recover=0.005", "arm_after=0.005",
                "p_max=2.2e5"], "steps:0.5=-60,40", 1.2, {}),
}
# Settings the loop of today needs to run the same scenario, added where the loop takes them (the recording
# loop had none of them).  arm_samples: an arming and an auto-recover also count the healthy datagrams in a row
# (50 by default); the recording armed on arm_after (auto_recover) alone, here 5 ms, that is 6 datagrams at one a
# tick, so 5 of them leave the time rule deciding, as it did.
TODAY = {"faults": ["arm_samples=5"]}
# The rig's sensor models of the recording: a tracker with 1.4 mm of white noise per sample and no static-accuracy
# field, pressure sensors with an offset only (the datasheet models came later, src/birthsim/sensing.py; with these
# settings they read bit for bit as the recording's: their own draws come from a generator of their own).
RIG_TODAY = ["tracker.noise_rms=1.4e-3", "tracker.accuracy_rms=0", "pressure.span_error=0",
             "pressure.nonlinearity=0", "pressure.hysteresis=0"]


def _known(cfg, sets):
    """The ``table.key=value`` settings of ``sets`` that the configuration ``cfg`` has (a recording's has fewer)."""
    out = []
    for s in sets:
        table, key = s.split("=")[0].split(".")
        if key in getattr(getattr(cfg, table), "__dataclass_fields__", {}):
            out.append(s)
    return out

# Controller parameters of today that the recording's laws did not have, set to what the recording did: the
# force integrators' anti-windup (models/antiwindup.py; it holds them while a valve saturates during the arming
# moves from atmospheric chambers, which the recording's integrators did not).
TODAY_PARAMS = {"ctl_antiwindup": 0.0}


# Refusals worded since the recording: a negative schedule value is named with its bound (as --set words it),
# and a move names the first failing point along its path as such.  (today's pattern, the recording's words)
WORDING = [(re.compile(r"^set: (\w+) = (-?[0-9.e+-]+) \S+ is outside \[.*$"),
            lambda m: f"set: {m[1]} = np.float64({float(m[2])!r}) must be a finite non-negative number"),
           (re.compile(r"^(\w+): the first failing point along the path, \(x_c, y_c\) = (.*)$"),
            lambda m: f"{m[1]} (x_c, y_c) = {m[2]}" if ") m: q = " in m[2] else f"{m[1]}: (x_c, y_c) = {m[2]}")]


def as_recorded(reply: dict) -> dict:
    """A reply of today's loop in the recording's terms: the recording counted ``status`` requests among the
    ``accepted`` commands of a ``status`` reply; today's loop counts them apart (``commands.status``); its
    refusals had the words of before (``WORDING``)."""
    reply = {k: v for k, v in reply.items() if k not in ("F_hat_x", "F_hat_y")}   # the force readout: today's
    if isinstance(reply.get("error"), str):
        for pattern, old in WORDING:
            m = pattern.match(reply["error"])
            if m:
                reply = {**reply, "error": old(m)}
    c = reply.get("commands")
    if not isinstance(c, dict) or "status" not in c:
        return reply
    c = dict(c)
    c["accepted"] = c.get("accepted", 0) + c.pop("status")
    return {**reply, "commands": c}
# the columns compared: every tick for the discrete ones, every EVERY-th tick for the signals (a smaller file;
# a difference anywhere propagates into the closed loop's signals)
DISCRETE = ("k", "state", "faults", "n_faults")
SIGNALS = ("y1", "y2", "v1", "v2", "K_pneu1", "K_pneu2", "x_cd", "y_cd", "y_d1", "v_d1", "K_pneud1", "K_clx",
           "U_p1", "U_n1", "U_p2", "U_n2", "xi1", "xi2", "z1", "z5", "x_c", "y_c")
EVERY = 10


def run(name, lib, tmp):
    sets, forces, duration, commands = SCENARIOS[name]
    sets = [*sets, *(s for s in TODAY.get(name, ()) if s.split("=")[0] in LoopConfig.__dataclass_fields__)]
    cfg = override(LoopConfig(), sets)
    rig = SimRig(cfg, lib, override(RigConfig(), _known(RigConfig(), RIG_TODAY)), ForceSchedule.parse(forces))
    base = Path(tmp) / name
    today = {n: v for n, v in TODAY_PARAMS.items() if n in params.NAMES}
    loop = ControlLoop(lib, cfg, rig, VirtualClock(), base, duration, command_port=0,
                       **({"p": params.pack(today)} if today else {}))
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", 0))
    serve = loop._commands

    def with_commands(t, k):             # the command channel's requests, each sent just before its tick reads
        if k in commands:
            req = {**commands[k], "id": k, "token": loop.cmd.token}
            client.sendto(json.dumps(req).encode(), ("127.0.0.1", loop.cmd.port))
        serve(t, k)
    loop._commands = with_commands
    loop.run()
    client.settimeout(2.0)
    replies = [json.loads(client.recvfrom(65536)[0]) for _ in commands]
    client.close()
    data = ticklog.read(base)
    events = [e for e in ticklog.read_events(base) if e.get("event") in ("fault", "state", "arm", "tare", "command")]
    return ({**{c: data[c] for c in DISCRETE}, **{c: data[c][::EVERY] for c in SIGNALS}}, events, replies)


def main(out):
    lib = birthsim.load()
    arrays, meta = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in SCENARIOS:
            cols, events, replies = run(name, lib, tmp)
            for c, v in cols.items():
                arrays[f"{name}/{c}"] = v
            meta[name] = {"events": events, "replies": replies}
    np.savez_compressed(out, __meta__=np.array(json.dumps(meta, default=float)), **arrays)


if __name__ == "__main__":
    main(sys.argv[1])
