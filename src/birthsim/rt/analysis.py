"""Quasi-static stiffness from a rig log (eq. B.1): mean force over mean displacement.

For each plateau of the applied force (found from the rig log's F_ex, F_ey), the
displacement is the mean true end-effector position over the settled part of the plateau
(after ``settle`` seconds) minus the mean over the ``rest`` seconds before it::

    python -m birthsim.rt.analysis runs/rt/rig
"""
from __future__ import annotations

import argparse

import numpy as np

from .. import rtlog


def plateaus(t, F, threshold=1.0, min_len=0.3):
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
    """[{axis, t_on, t_off, F, dx, K}] for every force plateau of a rig log (dict of columns or path)."""
    d = rtlog.read(rig_log) if not isinstance(rig_log, dict) else rig_log
    t = d["t"]
    out = []
    for axis, fcol, pcol in (("x", "F_ex", "x_c"), ("y", "F_ey", "y_c")):
        for t_on, t_off, _ in plateaus(t, d[fcol]):
            before = (t >= t_on - rest) & (t < t_on)
            level = np.median(d[fcol][(t >= t_on) & (t <= t_off)])
            settled = (t >= t_on + settle) & (t <= t_off) & (np.abs(d[fcol] - level) <= 0.02 * abs(level))
            if not before.any() or not settled.any():
                continue
            F = float(np.mean(d[fcol][settled]))
            dx = float(np.mean(d[pcol][settled]) - np.mean(d[pcol][before]))
            out.append({"axis": axis, "t_on": t_on, "t_off": t_off, "F": F, "dx": dx,
                        "K": F / dx if dx != 0 else float("inf")})
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m birthsim.rt.analysis", description=__doc__.split("\n\n")[0])
    ap.add_argument("rig_log")
    ap.add_argument("--settle", type=float, default=0.5)
    a = ap.parse_args(argv)
    for r in stiffness(a.rig_log, a.settle):
        print(f"{r['axis']}: {r['t_on']:.2f}-{r['t_off']:.2f} s  F = {r['F']:+.1f} N  d = {r['dx'] * 1e3:+.1f} mm  "
              f"K = {r['K']:.0f} N/m")


if __name__ == "__main__":
    main()
