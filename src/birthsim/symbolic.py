"""The CasADi evaluation path: the registry's functions built from the symbolic models.

Used by ``birthsim.load(generated=False)`` and the no-``--generated`` simulator path.  The
functions that read a valve map take it as their input ``valve_map`` (the packed vector of
``birthsim_models.valve_data``): :func:`functions` looks it up with CasADi's parametric
interpolants (``birthsim_models.valve.Lookup.symbolic``: one build serves every map, and
the map may be symbolic); :func:`for_map` builds one function for one map, its tables
constants of the interpolants (``Lookup.baked``), without the ``valve_map`` input: what
the loader's CasADi functions and the simulator evaluate, since CasADi's virtual machine
copies every input, the whole map at every call.
"""
from __future__ import annotations

import functools


@functools.lru_cache(maxsize=1)
def _build():
    from birthsim_codegen import registry
    from birthsim_models import valve

    return {spec.name: f for spec, f in registry.build_all(valve.Lookup.symbolic())}


def functions(manifest: dict | None = None) -> dict:
    """{name: casadi.Function} of every registry function (``manifest``: unused, kept for the callers)."""
    return _build()


@functools.lru_cache(maxsize=16)
def _for_map(name: str, digest: str, vector_bytes: bytes):
    import numpy as np

    from birthsim_codegen import registry
    from birthsim_models import valve

    specs = {s.name: s for s in registry.specs()}
    return specs[name].build(registry.Context(valve.Lookup.baked(np.frombuffer(vector_bytes))))


def for_map(name: str, vector) -> "casadi.Function":  # noqa: F821
    """Registry function ``name`` with the packed map ``vector`` built in (no ``valve_map`` input)."""
    import numpy as np

    from birthsim_models import valve_data

    v = np.ascontiguousarray(vector, dtype=float)
    return _for_map(name, valve_data.digest(v), v.tobytes())
