"""Simulation logs on disk: NumPy ``.npz`` (and MATLAB ``.mat`` on request).

An ``.npz`` log holds one 1-D array per signal, all of one length (one sample every
``log_every`` control periods, at the period's start), plus ``columns`` (the signal names
in order) and ``meta`` (a JSON string: scenario, controller, content hash, the valve maps of
the plant and of the controller with their SHA-256, ``units`` (signal -> unit),
``log_every``, ``dtype``, ``dt_log``).  Read it with
``numpy.load(path)`` or :func:`load`.

Signals: ``t`` (s); the plant state y1, y2 (m), v1, v2 (m/s), P_p1..P_n2 (Pa),
T_p1..T_n2 (K); ``x_c``, ``y_c`` (m) and the references ``x_cd``, ``y_cd``; the joint
references of the ``ref`` layout (:mod:`birthsim_models.layout`); the schedule K_clx, K_cly
(N/m), B_cl1, B_cl2 (N s/m); the forces F_ex, F_ey (N) and the external-force observer's
estimate F_hat_x, F_hat_y (N, :func:`observed_force`); the voltages U_* (V); the
controller's integrators xi1, xi2 and the observer's states obs_x, obs_y (N s); its errors
z1..z8 (backstepping: eqs. 23-50; impedance: position, velocity, force and stiffness errors); the virtual flows q_mA2,
q_mT2, q_mA1, q_mT1 and the requested and delivered chamber flows (kg/s); the gains C1,
C2, C5, C6 (1/s) and K_cl1, K_cl2 (N/m).  ``meta["units"]`` gives every signal's unit.

Size.  A log keeps every :data:`LOG_EVERY`-th control period in :data:`LOG_DTYPE` by
default (``t`` always in float64): the paper's job (``make run``, six logs) writes about
5 MB instead of 100 MB.  The tables, ``summary.json`` and the figures are computed from
the full-rate run in memory, never from the log, so they are not coarser.  A run that did
not end ``ok`` (diverged, out of the model) is logged at every period: its last
moments are what a post-mortem reads.  ``--log-every 1 --log-dtype float64`` of
``python -m birthsim.run`` keeps everything.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from birthsim_models import layout as L

from . import inputs

# One sample per 10 control periods (100 Hz at the default 1 ms): resolves everything below 50 Hz, above the
# closed loops' corner frequencies (gains C of eq. 63 up to about 200 1/s, 32 Hz) and far above the paper's
# time scales (0.2 s force ramps, 10 s periods); it is what keeps the paper's job under 10 MB of logs.   [own]
LOG_EVERY = 10
LOG_EVERY_MAX = 1000    # one sample per second at 1 ms: coarser would miss the 0.2 s force ramps   [own]
# float32 keeps 24 bits: 6e-8 relative, i.e. 0.02 um at 0.35 m, 0.04 Pa at 7 bar, far below the sensors' noise
# (NOTES 3); t stays float64 (float32 would lose the 1 ms grid after 4.6 h of simulated time)
LOG_DTYPE = "float32"
LOG_DTYPES = ("float32", "float64")


class LogSettingError(ValueError):
    """A ``--log-every`` or ``--log-dtype`` that the log writer refuses (the message names value and bound)."""


def check_log_every(value) -> int:
    """``value`` (an int or its text) as a whole number of control periods in [1, LOG_EVERY_MAX]."""
    try:
        n = int(str(value).strip())
    except ValueError:
        n = None
    if n is None or not 1 <= n <= LOG_EVERY_MAX or str(n) != str(value).strip():
        raise LogSettingError(f"--log-every {value} is not a whole number of control periods in [1, {LOG_EVERY_MAX}]")
    return n


def check_log_dtype(value: str) -> str:
    if value not in LOG_DTYPES:
        raise LogSettingError(f"--log-dtype {value} is not one of: {', '.join(LOG_DTYPES)}")
    return value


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


def observed_force(lib, res) -> np.ndarray:
    """(n, layout f_hat): the external-force observer's F_hat (N) at each period, every controller's.

    The observer (``models/observer.py``) is part of every controller's law and F_hat one of its
    outputs (the log's block ``F_hat``: F_hat_x, F_hat_y).  ``lib`` is unused (kept for the callers
    that pass it: the estimate is the logged one, not recomputed)."""
    return res.cols("F_hat")


def sample(cols: dict, every: int, dtype: str) -> dict:
    """The columns of a log as written: every ``every``-th sample, ``t`` in float64 and the rest in ``dtype``."""
    return {c: (v[::every] if c == "t" else v[::every].astype(dtype)) for c, v in cols.items()}


def save(path: Path, lib, res, mat: bool = False, record: dict | None = None, every: int = LOG_EVERY,
         dtype: str = LOG_DTYPE) -> Path:
    """Write ``res`` as ``path`` (.npz; .mat too with ``mat``): every ``every``-th period in ``dtype`` (all of it
    when the run did not end ok); ``record``: the run's :func:`birthsim.record.run_record`, kept in the meta."""
    every, dtype = check_log_every(every), check_log_dtype(dtype)
    if res.status != "ok":
        every = 1
    cols = sample(columns_of(lib, res), every, dtype)
    meta = {"scenario": res.scenario.name, "source": res.scenario.source, "controller": res.controller,
            "status": res.status, "content_hash": lib.manifest["content_hash"],
            "dt_control": res.scenario.dt_control, "dt_plant": res.scenario.dt_plant,
            "log_every": every, "dt_log": every * res.scenario.dt_control, "n_periods": res.n,
            "dtype": {"t": "float64", "other": dtype},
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
    """(signals, meta) of an .npz log (a regular file of at most ``inputs.RUN_LOG_MAX``, no pickled objects;
    InputFileError naming the file otherwise)."""
    z = inputs.load_npz(path, inputs.RUN_LOG_MAX)
    try:
        names = [str(c) for c in z["columns"]]
        return {c: z[c] for c in names}, json.loads(str(z["meta"]))
    except (KeyError, ValueError) as exc:
        raise inputs.InputFileError(f"{path}: not a birthsim run log ({type(exc).__name__}: {exc})") from None
