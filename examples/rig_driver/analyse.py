"""What the worked example's run shows: the closed-loop stiffness of each force window (eq. B.1, with
:mod:`birthsim.rt.analysis`, the analysis of ``python -m birthsim.rt.analysis``) and how well it holds the
reference at rest.

    python examples/rig_driver/analyse.py LOG.csv
"""
from __future__ import annotations

import sys

import numpy as np

from birthsim.rt import analysis

STATE_RUN = 1                    # layout LOOP_STATES: wait run safe stop


def read(path) -> dict:
    """The example's CSV log as a dict of columns."""
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {name: np.asarray(data[name], float) for name in data.dtype.names}


def rest_error(d: dict, t_from: float) -> float:
    """RMS distance (m) of the tracker's pose from the reference while running without force, from ``t_from`` s."""
    quiet = (d["t"] >= t_from) & (d["state"] == STATE_RUN) & (np.abs(d["F_ex"]) < analysis.F_THRESHOLD) & \
        (np.abs(d["F_ey"]) < analysis.F_THRESHOLD)
    if not quiet.any():
        raise analysis.AnalysisError("no record at rest while running")
    e = np.hypot(d["x_m"][quiet] - d["x_cd"][quiet], d["y_m"][quiet] - d["y_cd"][quiet])
    return float(np.sqrt(np.mean(e * e)))


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print(__doc__.strip().splitlines()[-1].strip(), file=sys.stderr)
        return 2
    try:
        d = read(argv[0])
        for w in analysis.windows(d):
            print(analysis.format_window(w))
        print(f"at rest: RMS distance from the reference {1e3 * rest_error(d, analysis.SETTLE):.2f} mm")
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
