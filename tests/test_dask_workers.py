"""The workers of a sweep's Dask LocalCluster die with the sweep, even by ``kill -9`` (issue 22 item 7).

As the process engine's workers (``tests/test_security.py``): a real sweep on the local
cores, killed with SIGKILL once it has recorded a run (so every worker had its plugin set up
before its first task), then every child process of the sweep -- the Dask workers and the
resource tracker -- must be gone within a bound.  The bound is generous for a shared
machine; the outcome asserted is that none outlived it.
"""
import os
import signal
import subprocess
import sys
import time

import pytest
from test_security import _alive, _children  # the /proc helpers of the sweep-kill test

BOUND = 20.0         # s for the children to end after the kill (the watchdog polls every 0.5 s)
# short runs (0.3 s of the disturbance scenario), many of them: the first is recorded soon, the last far later
SWEEP = """
[sweep]
name = "dask_kill"
scenario = "disturbance"
set = ["duration=0.3", "settle=0.1", "force.y_on=0.05", "force.x_on=0.1", "force.y_off=0.2", "force.x_off=0.25",
       "force.ramp=0.02", "force.measure=0.02", "force.rest=0.02"]
controllers = ["backstepping"]
samples = 2000
seed = 7

[plant]
M = { dist = "uniform", low = 1.8, high = 2.2 }
"""


def _cmdline(pid):
    try:
        return open(f"/proc/{pid}/cmdline").read().replace("\0", " ")
    except OSError:
        return ""


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads /proc")
def test_dask_workers_die_with_a_killed_sweep(tmp_path):
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = tmp_path / "s"
    spec = tmp_path / "dask_kill.toml"
    spec.write_text(SWEEP)
    proc = subprocess.Popen([sys.executable, "-m", "birthsim.sweep", str(spec), "--out", str(out),
                             "--engine", "dask", "--jobs", "2", "--quiet", "--no-figures"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=repo, start_new_session=True)
    kids = []
    try:
        t_end = time.monotonic() + 120
        rows = out / "results.jsonl"
        while time.monotonic() < t_end and not (rows.exists() and rows.stat().st_size > 0):
            assert proc.poll() is None, "the sweep ended before its first run"
            time.sleep(0.05)
        kids = _children(proc.pid)
        workers = [k for k in kids if "spawn_main" in _cmdline(k)]
        assert len(workers) == 2, [_cmdline(k) for k in kids]
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        t_end = time.monotonic() + BOUND
        while time.monotonic() < t_end and any(_alive(k) for k in kids):
            time.sleep(0.05)
        assert not [k for k in kids if _alive(k)], "processes outlived the killed sweep"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        for k in kids:                                            # never leave one behind, even on failure
            if _alive(k):
                os.kill(k, signal.SIGKILL)


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads /proc")
def test_the_plugin_alone_ends_a_worker_whose_parent_was_killed(tmp_path):
    """:class:`DieWithClient` without distributed's own guard: a parent process, its child with the plugin
    set up (as a LocalCluster's worker is), the parent killed by SIGKILL, then the child must end."""
    child = ("import os, sys, time\nfrom birthsim.batch.dask_plugin import DieWithClient\n"
             "DieWithClient(os.getppid()).setup(None)\nprint(os.getpid(), flush=True)\ntime.sleep(600)\n")
    parent = subprocess.Popen([sys.executable, "-c", "import subprocess, sys, time\n"
                               f"subprocess.Popen([sys.executable, '-c', {child!r}])\ntime.sleep(600)\n"],
                              stdout=subprocess.PIPE, text=True, start_new_session=True)
    pid = None
    try:
        pid = int(parent.stdout.readline())
        assert _alive(pid)
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(timeout=10)
        t_end = time.monotonic() + BOUND
        while time.monotonic() < t_end and _alive(pid):
            time.sleep(0.05)
        assert not _alive(pid), "the worker outlived its killed parent"
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait(timeout=10)
        if pid and _alive(pid):
            os.kill(pid, signal.SIGKILL)
