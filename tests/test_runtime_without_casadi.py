"""The compiled path needs no CasADi: load, call, simulate with CasADi made unimportable; every
runtime entry point imports with CasADi and SymPy made unimportable."""
import subprocess
import sys

import pytest

SCRIPT = r"""
import sys
sys.modules["casadi"] = None          # any 'import casadi' now raises ImportError
import numpy as np
import birthsim
from birthsim import scenario, sim, metrics
lib = birthsim.load()
q = lib.ikm(pos=[0.281, -0.010])
assert np.allclose(lib.fkm(q=q), [0.281, -0.010], atol=1e-12)
sc = scenario.load("disturbance", ["duration=1.5", "settle=0.1", "force.y_on=0.2", "force.x_on=0.6",
                                   "force.y_off=1.0", "force.x_off=1.4", "force.ramp=0.05", "force.measure=0.2"])
r = sim.simulate(lib, sc, "backstepping", progress=False)
assert r.n == 1500 and len(metrics.stiffness(r)) == 3
assert "casadi" not in [m for m, v in sys.modules.items() if v is not None]
print("ok")
"""


def test_compiled_runtime_imports_no_casadi():
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"


# every module a user runs (python -m ...) or a sweep worker imports; the tick-log module
# under both its names (the package module and the command-line entry point)
ENTRY_POINTS = ["birthsim.run", "birthsim.sim", "birthsim.valve", "birthsim.valve_maps", "birthsim.loop",
                "birthsim.rt.control_loop", "birthsim.rig", "birthsim.rt.rig_server", "birthsim.rt.rigsim",
                "birthsim.sweep", "birthsim.batch.worker", "birthsim.batch.runner", "birthsim.rt.ticklog",
                "birthsim.rtlog", "birthsim.rt.analysis", "birthsim.zwidth", "birthsim.linearize", "birthsim.mcu"]

IMPORT_BLOCKED = r"""
import importlib, sys
sys.modules["casadi"] = None          # any 'import casadi' or 'import sympy' now raises ImportError
sys.modules["sympy"] = None
importlib.import_module(sys.argv[1])
print("ok")
"""


@pytest.mark.parametrize("module", ENTRY_POINTS)
def test_runtime_entry_point_imports_without_symbolic_tools(module):
    """Each entry point imports in a fresh interpreter with CasADi and SymPy unimportable."""
    out = subprocess.run([sys.executable, "-c", IMPORT_BLOCKED, module], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, f"import {module} with casadi and sympy blocked:\n{out.stderr}"
    assert out.stdout.strip() == "ok"
