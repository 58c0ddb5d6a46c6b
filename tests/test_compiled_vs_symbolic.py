"""Acceptance 1: every compiled function equals its CasADi twin.

The compiled library (generated C, ctypes) and ``birthsim.load(generated=False)`` (the
symbolic models evaluated by CasADi's virtual machine) must agree to about 1e-12
relative, at random admissible points: joint positions over the whole stroke inside the
workspace, speeds within +/-0.5 m/s, pressures 1-7 bar absolute, temperatures 280-330 K,
with default and with perturbed (+/-2 %) parameter vectors; the plant's functions also
with its LuGre friction law switched on.  Every function of the manifest is compared; an
input name the sampler does not know fails the test.
"""
from __future__ import annotations

import numpy as np
import pytest

from birthsim_models import layout as L

from conftest import HALF_STROKE, Sampler, assert_close, lugre_params, manifest_function_names, perturbed_params

FUNCTIONS = manifest_function_names()
N_POINTS = 100
RTOL = 1e-12


def _as_dict(out):
    return dict(out) if isinstance(out, dict) else {"out": out}


def _compare(lib, sym, name, draw_inputs):
    """Evaluate both back ends at the drawn points; compare output by output.

    The absolute floor of each output component is RTOL times the largest magnitude that
    component takes over the sample (a typical size of that quantity).
    """
    f_c, f_s = getattr(lib, name), getattr(sym, name)
    got, want = {}, {}
    for k in range(N_POINTS):
        inputs = draw_inputs(k)
        for key, v in _as_dict(f_c(**inputs)).items():
            got.setdefault(key, []).append(np.asarray(v, float))
        for key, v in _as_dict(f_s(**inputs)).items():
            want.setdefault(key, []).append(np.asarray(v, float))
    names = [n for n, _ in f_c.outputs]
    assert list(got) == list(want) == (["out"] if len(names) == 1 else names)
    for key in got:
        a, b = np.stack(got[key]), np.stack(want[key])
        assert_close(a, b, RTOL, scale=np.max(np.abs(b), axis=0), what=f"{name}.{key} compiled vs CasADi")


def test_every_manifest_function_is_covered(lib, sym):
    # the parametrization below is read from generated/manifest.json at collection time
    assert lib.functions == FUNCTIONS
    assert sym.functions == FUNCTIONS
    assert len(FUNCTIONS) == len(set(FUNCTIONS))


@pytest.mark.parametrize("name", FUNCTIONS)
def test_compiled_equals_symbolic(name, lib, sym, rng):
    def draw(k):
        p = None if k % 2 == 0 else perturbed_params(rng)
        return Sampler(lib, rng, p).inputs_for(getattr(lib, name))

    _compare(lib, sym, name, draw)


# Beyond the admissible box: pistons slightly into the end stops (penalty branch of
# dynamics.end_stop_forces), pressures 0.5-8 bar (clamping of the valve map grid),
# chamber-flow requests beyond what the valves deliver (saturation of the inverse map).
WIDE = {
    "x": lambda s: np.concatenate([s.u(-1.02, 1.02, 2) * HALF_STROKE, s.qdot(),
                                   s.u(0.5e5, 8e5, 4), s.temperatures(), s.zb()]),
    "P": lambda s: s.u(0.5e5, 8e5, 4),
    "q_m": lambda s: s.u(-8e-3, 8e-3, 4),
    "meas": lambda s: np.concatenate([s.q(), s.qdot(), s.u(0.5e5, 8e5, 4)]),
}


@pytest.mark.parametrize("name", ["valve_flow", "valve_voltage", "plant_rhs", "plant_rhs_flows",
                                  "plant_step", "plant_energy", "backstepping", "impedance"])
def test_compiled_equals_symbolic_outside_the_grid(name, lib, sym, rng):
    def draw(k):
        s = Sampler(lib, rng)
        inputs = s.inputs_for(getattr(lib, name))
        for key in inputs.keys() & WIDE.keys():
            inputs[key] = WIDE[key](s)
        return inputs

    _compare(lib, sym, name, draw)


# The plant's LuGre branch (friction_lugre = 1): every function that reads the friction law or
# the bristles, at default and perturbed LuGre parameters; the speeds include rest and
# creeping (|v| down to 1e-9 m/s: the series branch of the exact bristle update).
LUGRE_FUNCTIONS = ["lugre_friction", "lugre_bristle_update", "plant_rhs", "plant_rhs_flows", "plant_step",
                   "plant_step_lugre", "plant_step_flows", "plant_energy"]


@pytest.mark.parametrize("name", LUGRE_FUNCTIONS)
def test_compiled_equals_symbolic_lugre(name, lib, sym, rng):
    def draw(k):
        p = lugre_params() if k % 2 == 0 else perturbed_params(rng, base=lugre_params())
        s = Sampler(lib, rng, p)
        inputs = s.inputs_for(getattr(lib, name))
        v = inputs["x"][L.STATE["qdot"]] if "x" in inputs else inputs["qdot"]
        if k % 4 == 1:
            v[:] = 0.0
        elif k % 4 == 3:
            v *= 10.0 ** s.u(-9, -2)
        return inputs

    _compare(lib, sym, name, draw)


@pytest.mark.parametrize("backend", ["lib", "sym"])
@pytest.mark.parametrize("name", FUNCTIONS)
def test_batch_equals_single_calls(name, backend, request, rng):
    """Library.<f>.batch: inputs with a leading axis n vary per call, p is shared."""
    lib = request.getfixturevalue("lib")
    f = getattr(request.getfixturevalue(backend), name)
    s = Sampler(lib, rng, perturbed_params(rng))
    draws = [s.inputs_for(f) for _ in range(5)]
    stacked = {k: np.stack([d[k] for d in draws]) for k in draws[0] if k != "p"}
    got = _as_dict(f.batch(**stacked, p=s.p))
    for k, d in enumerate(draws):
        for key, v in _as_dict(f(**d)).items():
            assert_close(got[key][k], v, rtol=1e-14, scale=np.max(np.abs(v)), what=f"{name}.batch[{k}].{key}")


@pytest.mark.parametrize("backend", ["lib", "sym"])
def test_batch_of_one_point(backend, request):
    """A batch axis of length 1 is a batch too: shape (1, 2) in, (1, 2) out."""
    f = request.getfixturevalue(backend).fkm
    q = np.array([[0.01, -0.02]])
    out = f.batch(q=q)
    assert np.shape(out) == (1, 2), np.shape(out)
    assert_close(out[0], f(q=q[0]), rtol=1e-15, scale=0.1, what="fkm.batch of one point")
