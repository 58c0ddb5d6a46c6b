"""The CasADi evaluation path: the registry's functions built from the symbolic models.

Used by ``birthsim.load(generated=False)`` and the no-``--generated`` simulator path.
"""
from __future__ import annotations

import functools
from pathlib import Path

from birthsim_codegen import provenance


@functools.lru_cache(maxsize=4)
def _build(map_path: str):
    from birthsim_codegen import registry, valve_map
    from birthsim_models import valve

    U, P, Q = valve_map.read(Path(map_path))
    return {spec.name: f for spec, f in registry.build_all(valve.ValveTable(U, P, Q))}


def functions(manifest: dict) -> dict:
    p = Path(manifest["valve_map"]["file"])
    return _build(str(p if p.is_absolute() else provenance.REPO / p))
