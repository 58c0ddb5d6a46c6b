"""The CasADi evaluation path: the registry's functions built from the symbolic models.

Used by ``birthsim.load(generated=False)`` and the no-``--generated`` simulator path.  The
functions that read a valve map take it as their input ``valve_map`` (the packed vector of
``birthsim_models.valve_data``), looked up by CasADi's interpolants
(``birthsim_models.valve.Lookup.symbolic``): one build serves every map.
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
