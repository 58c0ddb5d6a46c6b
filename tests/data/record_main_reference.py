"""Record the reference values of tests/test_fast_paths.py: ``python tests/data/record_main_reference.py``.

Run once on the sources before the algebraic kinematics (main at d440e78), it writes
``tests/data/main_reference.npz``: every generated function at random admissible inputs
(the inputs are stored with the outputs, point k of a function in row k of each array),
default parameters and LuGre's, and the logs of
closed-loop runs (one row in ``RUN_EVERY``), so that the rewritten kinematics can be held to
the previous numbers (1e-12 relative) without the previous code.  ``--digests DIR`` also
writes the SHA-256 of each whole run log there (bit-identity checks while changing code).
"""
from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

import birthsim  # noqa: E402
from birthsim import scenario, sim  # noqa: E402
from birthsim_models import params  # noqa: E402

from conftest import SEED, Sampler  # noqa: E402

N_POINTS = 24
RUN_EVERY = 250
# (scenario, overrides, controller): the paper's runs, both plant friction laws
RUNS = [("disturbance", [], "backstepping"),
        ("disturbance", ["params.friction_lugre=1"], "backstepping"),
        ("tracking", ["duration=5.0"], "impedance"),
        ("tracking", ["duration=5.0"], "backstepping_full"),
        ("tracking", ["duration=5.0", "params.friction_lugre=1"], "impedance"),
        ("circle", ["duration=5.0"], "backstepping")]


def run_key(name, overrides, controller) -> str:
    return "|".join([name, controller, *overrides])


def main(argv) -> None:
    lib = birthsim.load()
    out = {}
    for law, p in (("eq9", params.defaults()), ("lugre", params.pack({"friction_lugre": 1.0}))):
        for name in json.loads((HERE.parent.parent / "generated" / "manifest.json").read_text())["functions"]:
            name = name["name"]
            fn = getattr(lib, name)
            rng = np.random.default_rng([SEED, law == "lugre", sum(map(ord, name))])
            s = Sampler(lib, rng, p=p)
            rows: dict = {}
            for _ in range(N_POINTS):
                ins = s.inputs_for(fn)
                res = fn(**ins)
                outs = [res] if len(fn.outputs) == 1 else [res[o] for o, _ in fn.outputs]
                for i_name, v in ins.items():
                    if i_name not in ("p", "valve_map"):
                        rows.setdefault(f"fn/{law}/{name}/in/{i_name}", []).append(np.asarray(v, float))
                for (o_name, _), v in zip(fn.outputs, outs, strict=True):
                    rows.setdefault(f"fn/{law}/{name}/out/{o_name}", []).append(np.asarray(v, float))
            out.update({k: np.stack(v) for k, v in rows.items()})
    digests = {}
    for sc_name, overrides, controller in RUNS:
        r = sim.simulate(lib, scenario.load(sc_name, overrides), controller, progress=False)
        key = run_key(sc_name, overrides, controller)
        out[f"run/{key}"] = r.log[::RUN_EVERY]
        digests[key] = hashlib.sha256(np.ascontiguousarray(r.log).tobytes()).hexdigest()
    np.savez_compressed(HERE / "main_reference.npz", **out)
    if len(argv) > 1 and argv[0] == "--digests":
        Path(argv[1]).write_text(json.dumps(digests, indent=1) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
