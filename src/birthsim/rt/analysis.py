"""Quasi-static stiffness from a rig log (eq. B.1): mean force over mean displacement.

For each plateau of an applied force (found from the rig log's F_ex, F_ey), the
displacement is the mean true end-effector position over the settled part of the
plateau (from ``settle`` seconds after its start, force within ``LEVEL_BAND`` of its
level) minus the mean over the ``rest`` seconds before the plateau.  The settled part is
split as Table 4 splits the disturbances: ``direction`` "x" or "y" while the other force
is off, "xy" while both act (one entry per loaded axis).  The offline simulator measures
from the reference instead of the rest position (:func:`birthsim.metrics.stiffness`);
on a rig the reference is the rest position only when the controller has no steady
error, which this baseline does not assume::

    python -m birthsim.rt.analysis runs/rt/rig [--K-set 1500]
"""
from __future__ import annotations

import argparse

import numpy as np

from . import ticklog

F_THRESHOLD = 1.0      # N: a force above this is "applied"
MIN_PLATEAU = 0.3      # s: shorter force intervals are not plateaus
LEVEL_BAND = 0.02      # fraction of the plateau's force level: the force is "at its level"


def plateaus(t, F, threshold=F_THRESHOLD, min_len=MIN_PLATEAU):
    """[(t_on, t_off, mean F)] of the intervals where |F| > threshold (N) for at least min_len s."""
    on = np.abs(F) > threshold
    out, i, n = [], 0, len(t)
    while i < n:
        if on[i]:
            j = i
            while j < n and on[j]:
                j += 1
            if t[j - 1] - t[i] >= min_len:
                out.append((float(t[i]), float(t[j - 1]), float(np.mean(F[i:j]))))
            i = j
        else:
            i += 1
    return out


def stiffness(rig_log, settle=0.5, rest=0.5):
    """[{axis, direction, t_on, t_off, F, dx, K}] for every force plateau of a rig log.

    ``rig_log``: a dict of columns or a log path.  One entry per plateau of each axis
    and per part of it (that axis alone, both axes), when that part has settled samples.
    """
    d = ticklog.read(rig_log) if not isinstance(rig_log, dict) else rig_log
    t = d["t"]
    out = []
    for axis, fcol, pcol, other in (("x", "F_ex", "x_c", "F_ey"), ("y", "F_ey", "y_c", "F_ex")):
        for t_on, t_off, _ in plateaus(t, d[fcol]):
            before = (t >= t_on - rest) & (t < t_on) & (np.abs(d[other]) <= F_THRESHOLD)
            level = np.median(d[fcol][(t >= t_on) & (t <= t_off)])
            settled = (t >= t_on + settle) & (t <= t_off) & (np.abs(d[fcol] - level) <= LEVEL_BAND * abs(level))
            if not before.any():
                continue
            base = np.mean(d[pcol][before])
            alone = np.abs(d[other]) <= F_THRESHOLD
            for direction, part in ((axis, settled & alone), ("xy", settled & ~alone)):
                if part.any():
                    F = float(np.mean(d[fcol][part]))
                    dx = float(np.mean(d[pcol][part]) - base)
                    out.append({"axis": axis, "direction": direction, "t_on": t_on, "t_off": t_off, "F": F,
                                "dx": dx, "K": F / dx if dx != 0 else float("inf")})
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m birthsim.rt.analysis", description=__doc__.split("\n\n")[0])
    ap.add_argument("rig_log")
    ap.add_argument("--settle", type=float, default=0.5, help="s from a plateau's start to its measured part")
    ap.add_argument("--K-set", type=float, help="the requested Cartesian stiffness (N/m), to print the error")
    a = ap.parse_args(argv)
    for r in stiffness(a.rig_log, a.settle):
        err = f"  error {100 * (r['K'] - a.K_set) / a.K_set:+.1f} % of {a.K_set:g}" if a.K_set else ""
        print(f"{r['axis']} ({r['direction']:2s}): {r['t_on']:.2f}-{r['t_off']:.2f} s  F = {r['F']:+.1f} N  "
              f"d = {r['dx'] * 1e3:+.1f} mm  K = {r['K']:.0f} N/m{err}")


if __name__ == "__main__":
    main()
