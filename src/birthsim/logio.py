"""Simulation logs on disk: NumPy ``.npz`` (and MATLAB ``.mat`` on request).

An ``.npz`` log holds one 1-D array per signal, all of length n (one sample per control
period, at the period's start), plus ``columns`` (the signal names in order) and
``meta`` (a JSON string: scenario, controller, content hash, the valve maps of the plant and
of the controller with their SHA-256, units).  Read it with
``numpy.load(path)`` or :func:`load`.

Signals: ``t`` (s); the plant state y1, y2 (m), v1, v2 (m/s), P_p1..P_n2 (Pa),
T_p1..T_n2 (K); ``x_c``, ``y_c`` (m) and the references ``x_cd``, ``y_cd``; the joint
references of the ``ref`` layout (:mod:`birthsim_models.layout`); the schedule K_clx, K_cly
(N/m), B_cl1, B_cl2 (N s/m); the forces F_ex, F_ey (N); the voltages U_* (V); the
controller's integrators xi1, xi2; its errors z1..z8 (backstepping: eqs. 23-50;
impedance: position, velocity, force and stiffness errors); the virtual flows q_mA2,
q_mT2, q_mA1, q_mT1 and the requested and delivered chamber flows (kg/s); the gains C1,
C2, C5, C6 (1/s) and K_cl1, K_cl2 (N/m).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from birthsim_models import layout as L


def columns_of(lib, res) -> dict:
    n = res.n
    out = {"t": res.t}
    for i, c in enumerate(res.columns):
        out[c] = res.log[:, i]
    out["x_c"], out["y_c"] = res.pos[:, 0], res.pos[:, 1]
    out["x_cd"], out["y_cd"] = res.inputs.jet[:n, 0, 0], res.inputs.jet[:n, 1, 0]
    for lay, arr in ((L.REF, res.inputs.ref), (L.SCHED, res.inputs.sched), (L.FORCE, res.inputs.fext)):
        for c in lay.names:
            out[c] = lay.take(arr[:n], c)
    return out


def save(path: Path, lib, res, mat: bool = False, record: dict | None = None) -> Path:
    """Write ``res`` as ``path`` (.npz; .mat too with ``mat``); ``record``: the run's
    :func:`birthsim.record.run_record`, kept in the meta (what the run was)."""
    cols = columns_of(lib, res)
    meta = {"scenario": res.scenario.name, "source": res.scenario.source, "controller": res.controller,
            "status": res.status, "content_hash": lib.manifest["content_hash"],
            "dt_control": res.scenario.dt_control, "dt_plant": res.scenario.dt_plant,
            "backend": "compiled" if lib.generated else "casadi", "valve_maps": res.valve_maps,
            "units": {c: _unit(c) for c in cols}, "record": record}
    path = Path(path)
    np.savez_compressed(path, columns=np.array(list(cols)), meta=np.array(json.dumps(meta)), **cols)
    if mat:
        from scipy.io import savemat
        savemat(path.with_suffix(".mat"), {**cols, "meta": json.dumps(meta)}, do_compression=True)
    return path


_DERIVED_UNITS = {"t": "s", "x_c": "m", "y_c": "m", "x_cd": "m", "y_cd": "m"}


def _unit(name: str) -> str:
    """A log column's unit, from the layouts (the one table of units)."""
    if name in _DERIVED_UNITS:
        return _DERIVED_UNITS[name]
    for lay in (L.LOG, L.REF, L.SCHED, L.FORCE):
        if name in lay.names:
            return lay.unit(name)
    return "-"


def load(path: Path) -> tuple[dict, dict]:
    """(signals, meta) of an .npz log."""
    with np.load(path) as z:
        names = [str(c) for c in z["columns"]]
        return {c: z[c] for c in names}, json.loads(str(z["meta"]))
