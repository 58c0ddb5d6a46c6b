"""The fast paths of the simulator hold the numbers of the paths they replace.

1. One plant step per friction law: ``plant_step_eq9`` and ``plant_step_lugre`` evaluate
   their own law only; each gives, bit for bit, what ``plant_step`` (both laws, the
   parameter ``friction_lugre`` picks) gives for that parameter value, and the C driver
   (``birthsim_plant_advance``, ``birthsim_simulate``) steps with the one of the run's
   parameter.
"""
from __future__ import annotations

import ctypes

import numpy as np
import pytest

from birthsim_models import layout as L
from birthsim_models import params

from conftest import Sampler, lugre_params, perturbed_params

N_POINTS = 200
LAWS = {"eq9": params.defaults, "lugre": lugre_params}


def _bits(a) -> bytes:
    return np.ascontiguousarray(np.asarray(a, float)).tobytes()


# ----------------------------------------------------------------------------- 1. friction law per run

@pytest.mark.parametrize("law", LAWS)
def test_plant_step_of_one_law_is_plant_step(lib, rng, law):
    """plant_step_<law> == plant_step bit for bit at random states (default and perturbed
    parameters of that law), including states at rest (v = 0: the laws' kinks)."""
    specialised = getattr(lib, "plant_step_" + law)
    for k in range(N_POINTS):
        p = LAWS[law]() if k % 2 == 0 else perturbed_params(rng, base=LAWS[law]())
        s = Sampler(lib, rng, p=p)
        x = s.x()
        if k % 5 == 0:
            x[L.STATE["qdot"]] = 0.0
        args = dict(x=x, U=s.voltages(), F_cart=s.u(-50.0, 50.0, 2), h=1e-4, p=p)
        assert _bits(specialised(**args)) == _bits(lib.plant_step(**args)), (law, k)


@pytest.mark.parametrize("law", LAWS)
def test_driver_steps_with_the_law_of_its_parameter(lib, rng, law):
    """birthsim_plant_advance (the C driver's step loop) == repeated plant_step, bit for bit."""
    p = LAWS[law]()
    s = Sampler(lib, rng, p=p)
    for _ in range(10):
        x, U, F = s.x(), s.voltages(), s.u(-50.0, 50.0, 2)
        want = x.copy()
        for _ in range(5):
            want = lib.plant_step(x=want, U=U, F_cart=F, h=1e-4, p=p)
        got = x.copy()
        assert lib.driver.plant_advance(5, 1e-4, p, got, U, F) in (0, 5)    # ok or out of model: both step
        assert _bits(got) == _bits(want)


def test_driver_picks_the_step_of_the_law(lib):
    """birthsim_plant_step_fn: plant_step_lugre for friction_lugre = 1, plant_step_eq9 for 0."""
    cdll = lib.driver.cdll
    pick = cdll.birthsim_plant_step_fn
    pick.restype, pick.argtypes = ctypes.c_void_p, [ctypes.POINTER(ctypes.c_double)]
    for law, make in LAWS.items():
        p = np.ascontiguousarray(make())
        want = ctypes.cast(getattr(cdll, "birthsim_plant_step_" + law), ctypes.c_void_p).value
        assert pick(p.ctypes.data_as(ctypes.POINTER(ctypes.c_double))) == want, law
