"""Servovalve maps at run time: load a map file for the plant or the controller.

A map is data the generated code reads at run time (``birthsim_models.valve_data``):
:func:`load` reads a map file (format: ``birthsim_codegen.valve_map``), checks it (sizes,
bounds, flow strictly increasing in the voltage on every pressure row: NOTES 2), derives
the inverse tables and packs the vector every generated function that reads a map takes
as its input ``valve_map``.  Each error is one line naming the file, the value and its
bound (:class:`ValveMapError`).  Loads are cached by file (path, size, modification time).

The plant and the controller have a map each: the scenario table ``[valves]`` (``plant =
"..."``, ``controller = "..."``, relative to the scenario file; sweeps grid them as any
scenario key).  The default is the synthesized map ``data/valve/mpye5_m5_010b_synthetic.csv``.
How to measure a map on a rig: ``docs/valve_maps.md``.

No CasADi needed.
"""
from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from birthsim_codegen import provenance
from birthsim_codegen import valve_map as _file
from birthsim_models import valve_data
from birthsim_models.valve_data import ValveMapError, ValveTable

__all__ = ["DEFAULT_MAP", "ValveMap", "ValveMapError", "default", "load", "resolve"]

DEFAULT_MAP = _file.DEFAULT_MAP


@dataclass(frozen=True, eq=False)
class ValveMap:
    """One map file, checked and packed.

    ``path`` (resolved), ``sha256`` (of the file's bytes: the map's content hash; of the
    packed vector for a map made by :meth:`from_arrays`),
    ``table`` (grids, flows and the derived inverse tables), ``vector`` (the packed,
    read-only vector the generated code reads).
    """

    path: Path
    sha256: str
    table: ValveTable = field(repr=False)
    vector: np.ndarray = field(repr=False)

    @property
    def name(self) -> str:
        """The path relative to the repository when it is inside it, else absolute."""
        return provenance.repo_relative(self.path)

    @property
    def is_default(self) -> bool:
        return self.path == DEFAULT_MAP.resolve()

    @classmethod
    def from_arrays(cls, U, P, Q, name: str = "<arrays>") -> "ValveMap":
        """A map from arrays (Q[i, j] at P[i], U[j]; SI units), checked; its ``sha256`` is the
        packed vector's (no file).  For maps computed in Python (identification, studies)."""
        table = ValveTable(U, P, Q, name)
        vector = table.pack()
        return cls(Path(name), valve_data.digest(vector), table, vector)

    def describe(self) -> dict:
        """What a run records: file, content hash, grid sizes and ranges."""
        t = self.table
        return {"file": self.name, "sha256": self.sha256, "voltages": int(t.U.size), "pressures": int(t.P.size),
                "U_range_V": [float(t.U[0]), float(t.U[-1])], "P_range_Pa": [float(t.P[0]), float(t.P[-1])]}


def resolve(path: str | Path | None, base: Path | None = None) -> Path:
    """``path`` resolved against ``base`` (a folder; default the current one); None or "": the default map."""
    if path is None or str(path) == "":
        return DEFAULT_MAP.resolve()
    p = Path(path).expanduser()
    if not p.is_absolute() and base is not None:
        p = Path(base) / p
    return p.resolve()


@functools.lru_cache(maxsize=64)
def _load(path: Path, _size: int, _mtime_ns: int) -> ValveMap:
    data = path.read_bytes()
    U, P, Q = _file.read(path)
    table = ValveTable(U, P, Q, str(path))
    return ValveMap(path, hashlib.sha256(data).hexdigest(), table, table.pack())


def load(path: str | Path | None = None, base: Path | None = None) -> ValveMap:
    """The map of a file (relative paths against ``base``); None: the default map.  ValveMapError if unusable."""
    p = resolve(path, base)
    try:
        st = p.stat()
    except OSError as exc:
        raise ValveMapError(f"{p}: cannot read valve map: {exc.strerror or exc}") from None
    if not p.is_file():
        raise ValveMapError(f"{p}: valve map is not a file")
    return _load(p, st.st_size, st.st_mtime_ns)


def default() -> ValveMap:
    """The synthesized map (``data/valve/mpye5_m5_010b_synthetic.csv``, ``make valve-map``)."""
    return load(None)
