"""Quasi-static stiffness from a real-time log (eq. B.1): mean force over mean displacement, window by window.

The log is the UDP rig's own (``python -m birthsim.rig --log``) or the loop's log of a run
on the in-process simulated rig (``python -m birthsim.loop --backend sim --log``), which
carries the same ``F_ex``, ``F_ey``, ``x_c``, ``y_c`` (the force applied, the true
end-effector position).  A loop log of the in-process rig written before those columns
existed is read too: its forces from the force schedule in its meta at the rig's time
``t_rig``, its positions from the tracker's ``x_m``, ``y_m`` (a static-accuracy field of 1.4 mm RMS
plus 0.5 mm of white noise, NOTES 3).

Windows.  The time line is cut where the set of applied forces changes (a force is
applied above ``F_THRESHOLD``): each interval of at least ``MIN_PLATEAU`` with a force on
is one window, ``x`` (F_ex alone), ``y`` (F_ey alone) or ``xy`` (both), as Table 4 splits
the disturbances.  Its measured part starts ``settle`` seconds after the window opens and
keeps the samples whose forces are within ``LEVEL_BAND`` of their levels.  For each loaded
axis the displacement is the mean position over that part minus the mean over the
``rest`` seconds before that axis's force came on (where the other force is on then, as
F_ey before F_ex in the layout of section 7.2, a change of the cross-coupling between the
two counts in it, as in :func:`birthsim.metrics.stiffness`'s ``K_rest``); the offline
simulator measures from the reference instead (:func:`birthsim.metrics.stiffness`): on a
rig the reference is the rest position only when the controller has no steady error.

Set stiffness.  Each window's K_set is the stiffness the loop was asked for during it:
the loop log's ``K_clx``, ``K_cly`` (a live ``set`` retune shows up in the next window), a
rig log aligned with the loop's log by ``--loop`` (both carry CLOCK_MONOTONIC as ``mono``,
on one machine), else ``--K-set`` for every window::

    python -m birthsim.rt.analysis runs/rt/loop                     # an in-process run: K_set from the log
    python -m birthsim.rt.analysis runs/rt/rig --loop runs/rt/loop  # the UDP rig, K_set from the loop's log
    python -m birthsim.rt.analysis runs/rt/rig --K-set 1500

The loop's state.  A window measured while the loop was not controlling is marked, with the
share of its measured part: ``stopped`` (after the loop's last record, or its STOP: a rig
log aligned by ``--loop`` that runs on, or a rig log alone flagged ``RIG_CMD_TIMEOUT``, the
rig's own safe state when commands stop), ``safe`` (the loop in SAFE, or a rig log alone
flagged ``RIG_SAFE``), ``wait`` (the loop not yet armed).  What such a window measures is the
valves' closed mid position, not the controller.

Each window is printed once: its kind, its measured part, and per loaded axis F, the
displacement, K and its error from K_set; then its marks, if any.  Bad input (a missing or foreign log, a log
without forces, a setting out of its bounds) is refused in one line, exit status 2.
"""
from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from . import protocol, ticklog

F_THRESHOLD = 1.0      # N: a force above this is "applied" (the tracker-era hand forces of s8.2 are 30-40 N)
MIN_PLATEAU = 0.3      # s: shorter force intervals are not windows (the ramps of rigsim are 0.05 s)
LEVEL_BAND = 0.02      # fraction of a force's level: the force is "at its level"
SETTLE = 0.5           # s from a window's opening to its measured part: 3 B_cl/K_cl for 250 N s/m at 1500 N/m
REST = 0.5             # s before a force comes on: the rest position its displacement is measured from
SETTLE_MAX = 60.0      # s, --settle and --rest: six of the paper's 10 s periods; longer is a unit slip   [own]
K_SET_MAX = 1.0e6      # N/m, --K-set: the sanity bound of the scenarios' closed-loop stiffness
AXES = (("x", "F_ex", "x_c", "K_clx"), ("y", "F_ey", "y_c", "K_cly"))
# the loop's states (rt/safety.py: wait, run, safe, stop) and the marks of a window measured outside RUN
WAIT, RUN, SAFE, STOP = 0, 1, 2, 3
MARKS = {"stopped": "after the loop stopped", "safe": "loop in SAFE", "wait": "loop in WAIT (not armed)"}


class AnalysisError(ValueError):
    """A log the analysis cannot read, or a setting out of its bounds (one line, naming the value)."""


def plateaus(t, F, threshold=F_THRESHOLD, min_len=MIN_PLATEAU):
    """[(t_on, t_off, mean F)] of the intervals where |F| > threshold (N) for at least min_len s."""
    return [(float(t[i]), float(t[j - 1]), float(np.mean(F[i:j]))) for i, j in _runs(np.abs(F) > threshold)
            if t[j - 1] - t[i] >= min_len]


def _runs(mask):
    """[(i, j)]: the maximal runs mask[i:j] of True."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.flatnonzero(np.diff(m.astype(np.int8)))
    return list(zip(d[::2], d[1::2], strict=True))


def signals(log, loop=None) -> dict:
    """The columns the analysis reads, from a log (a path or a dict of columns): ``t``, the forces, the
    positions, and ``K_clx``, ``K_cly`` where the log (or the ``loop`` log, aligned by ``mono``) has them;
    ``source`` says where the forces and positions came from; ``loop_state`` (the loop's state at each sample,
    :data:`STOP` after its last record; NaN where unknown), from the log, the ``loop`` log or a rig log's flags."""
    meta = {}
    if isinstance(log, dict):
        d = log
    else:
        try:
            d = ticklog.read(log)
            meta = ticklog.read_meta(log).get("meta", {})
        except (OSError, ValueError, KeyError) as exc:
            raise AnalysisError(f"{log}: not a readable tick log ({exc})") from None
    if "t" not in d or not len(d["t"]):
        raise AnalysisError(f"{log}: the log has no records")
    out = {"t": np.asarray(d["t"], float), "source": "log"}
    if "F_ex" in d and "F_ey" in d:
        out["F_ex"], out["F_ey"] = d["F_ex"], d["F_ey"]
    elif (meta.get("rig") or {}).get("forces") and "t_rig" in d:
        from .rigsim import ForceError, ForceSchedule
        try:
            sched = ForceSchedule.parse(meta["rig"]["forces"])
        except ForceError as exc:
            raise AnalysisError(f"{log}: {exc}") from None
        tr = np.nan_to_num(np.asarray(d["t_rig"], float), nan=-1.0)
        F = np.array([sched(x) if x >= 0 else (0.0, 0.0) for x in tr]).reshape(-1, 2)
        out["F_ex"], out["F_ey"] = F[:, 0], F[:, 1]
        out["source"] = f"forces from the meta's schedule {meta['rig']['forces']!r}"
    else:
        raise AnalysisError(f"{log}: no force columns (F_ex, F_ey) and no force schedule in its meta: give the "
                            f"rig's log, or the loop's log of a run on the in-process rig (--backend sim)")
    if "x_c" in d and "y_c" in d:
        out["x_c"], out["y_c"] = d["x_c"], d["y_c"]
    elif "x_m" in d and "y_m" in d:
        out["x_c"], out["y_c"] = d["x_m"], d["y_m"]
        out["source"] += "; positions from the tracker (x_m, y_m)"
    else:
        raise AnalysisError(f"{log}: no end-effector positions (x_c, y_c or the tracker's x_m, y_m)")
    n = len(out["t"])
    out["loop_state"] = np.full(n, np.nan)
    if "state" in d:                                        # a loop's own log
        out["loop_state"] = np.asarray(d["state"], float)
    elif "flags" in d:                                      # a rig log: its flags, unless --loop says more
        f = np.nan_to_num(np.asarray(d["flags"], float)).astype(np.int64)
        out["loop_state"] = np.where(f & (protocol.RIG_CMD_TIMEOUT | protocol.RIG_EXIT), STOP,
                                     np.where(f & protocol.RIG_SAFE, SAFE, RUN)).astype(float)
    if "K_clx" in d and "K_cly" in d:
        out["K_clx"], out["K_cly"] = d["K_clx"], d["K_cly"]
    elif loop is not None:
        try:
            L = ticklog.read(loop) if not isinstance(loop, dict) else loop
        except (OSError, ValueError, KeyError) as exc:
            raise AnalysisError(f"--loop {loop}: not a readable tick log ({exc})") from None
        if "mono" not in d or "mono" not in L:
            raise AnalysisError(f"{log}: aligning with the loop's log needs the 'mono' column in both logs")
        i = np.searchsorted(L["mono"], d["mono"], side="right") - 1     # the loop's last record at or before
        ok = i >= 0
        for k in ("K_clx", "K_cly"):
            v = np.full(len(d["t"]), np.nan)
            v[ok] = L[k][i[ok]]
            out[k] = v
        if "state" in L and len(L["mono"]):
            dt = float(np.median(np.diff(L["mono"]))) if len(L["mono"]) > 1 else 0.0
            st = np.full(n, np.nan)
            st[ok] = L["state"][i[ok]]
            st[np.asarray(d["mono"]) > L["mono"][-1] + 2 * dt] = STOP     # the loop's log has ended: it stopped
            out["loop_state"] = st
    return out


def _marks(state, part) -> dict:
    """The shares (0-1) of a window's measured part in which the loop was not running, by mark (MARKS)."""
    s = state[part]
    n = max(len(s), 1)
    shares = {"stopped": np.sum(s == STOP) / n, "safe": np.sum(s == SAFE) / n, "wait": np.sum(s == WAIT) / n}
    return {k: float(v) for k, v in shares.items() if v > 0}


def windows(log, settle=SETTLE, rest=REST, K_set=None, loop=None) -> list[dict]:
    """One entry per window: ``index``, ``direction`` (x, y, xy), ``t_start``, ``t_end`` (its measured part, s),
    ``axes``: per loaded axis ``F`` (N), ``dx`` (m), ``K`` (N/m), ``K_set`` (N/m or None) and ``err_pct``; and
    ``marks``: the shares (0-1) of the measured part with the loop stopped, in SAFE or in WAIT (:data:`MARKS`;
    empty when it ran throughout)."""
    d = signals(log, loop)
    t = d["t"]
    on = {a: np.abs(d[f]) > F_THRESHOLD for a, f, _, _ in AXES}
    state = np.where(on["x"] & on["y"], 3, np.where(on["x"], 1, np.where(on["y"], 2, 0)))
    cuts = np.flatnonzero(np.diff(state)) + 1
    bounds = zip(np.r_[0, cuts], np.r_[cuts, len(t)], strict=True)
    out = []
    for i, j in bounds:
        kind = {1: "x", 2: "y", 3: "xy"}.get(int(state[i]))
        if kind is None or t[j - 1] - t[i] < MIN_PLATEAU:
            continue
        seg = slice(i, j)
        part = np.zeros(len(t), bool)
        part[seg] = t[seg] >= t[i] + settle
        for a, f, _, _ in AXES:
            if a in kind:
                level = np.median(d[f][seg])
                part &= np.abs(d[f] - level) <= LEVEL_BAND * abs(level)
        if not part.any():
            continue
        entry = {"index": len(out), "direction": kind, "t_start": float(t[part][0]), "t_end": float(t[part][-1]),
                 "axes": {}, "marks": _marks(d["loop_state"], part)}
        for a, f, pcol, kcol in AXES:
            if a not in kind:
                continue
            t_on = _force_on(t, on[a], i)                        # when this axis's force came on
            before = (t >= t_on - rest) & (t < t_on)
            if not before.any():
                continue
            F = float(np.nanmean(d[f][part]))
            dx = float(np.nanmean(d[pcol][part]) - np.nanmean(d[pcol][before]))
            K = F / dx if dx != 0 else math.inf
            ks = float(np.nanmedian(d[kcol][part])) if kcol in d and np.isfinite(d[kcol][part]).any() else K_set
            entry["axes"][a] = {"F": F, "dx": dx, "K": K, "K_set": ks,
                                "err_pct": 100.0 * (K - ks) / ks if ks else None}
        if entry["axes"]:
            out.append(entry)
    return out


def _force_on(t, on, i) -> float:
    """The time the force that is on at sample ``i`` came on (the start of its run)."""
    j = i
    while j > 0 and on[j - 1]:
        j -= 1
    return float(t[j])


def stiffness(rig_log, settle=SETTLE, rest=REST, K_set=None, loop=None) -> list[dict]:
    """[{axis, direction, window, t_on, t_off, marks, F, dx, K, K_set, err_pct}]: :func:`windows` flattened, one
    entry per window and loaded axis (``t_on``, ``t_off``: the window's measured part)."""
    return [{"axis": a, "direction": w["direction"], "window": w["index"], "t_on": w["t_start"], "t_off": w["t_end"],
             "marks": w["marks"], **v}
            for w in windows(rig_log, settle, rest, K_set, loop) for a, v in w["axes"].items()]


def _bounded(name, v, lo, hi, unit):
    if not (math.isfinite(v) and lo <= v <= hi):
        raise AnalysisError(f"{name} {v:g} is outside [{lo:g}, {hi:g}] {unit}")
    return v


def format_window(w) -> str:
    """One line per window: its kind, its measured part, per loaded axis F, d, K and the error from K_set."""
    parts = []
    for a, v in w["axes"].items():
        err = (f" ({v['err_pct']:+.1f} % of K_set {v['K_set']:g})" if v["err_pct"] is not None else "")
        parts.append(f"{a}: F = {v['F']:+.1f} N, d = {v['dx'] * 1e3:+.2f} mm, K = {v['K']:.0f} N/m{err}")
    head = f"window {w['index'] + 1:2d}  {w['direction']:2s}  {w['t_start']:7.2f}-{w['t_end']:7.2f} s  "
    marks = "; ".join(f"{MARKS[m]}: {100 * v:.0f} % of it" for m, v in w.get("marks", {}).items())
    return head + "; ".join(parts) + (f"  [{marks}]" if marks else "")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m birthsim.rt.analysis", description=__doc__.split("\n\n")[0])
    ap.add_argument("rig_log", help="the rig's log, or the loop's log of an in-process run (base name or any file)")
    ap.add_argument("--settle", type=float, default=SETTLE, help=f"s from a window's opening to its measured part "
                                                                f"(default {SETTLE:g})")
    ap.add_argument("--rest", type=float, default=REST, help=f"s before a force comes on: the rest position "
                                                            f"(default {REST:g})")
    ap.add_argument("--K-set", type=float, help="the requested Cartesian stiffness (N/m), for logs without K_clx")
    ap.add_argument("--loop", help="the loop's log of the same run: K_set per window from it (aligned by mono)")
    a = ap.parse_args(argv)
    try:
        _bounded("--settle", a.settle, 0.0, SETTLE_MAX, "s")
        _bounded("--rest", a.rest, 0.0, SETTLE_MAX, "s")
        if a.K_set is not None:
            _bounded("--K-set", a.K_set, 0.0, K_SET_MAX, "N/m")
            if a.K_set == 0:
                raise AnalysisError("--K-set 0 N/m: a stiffness to compare with must be positive")
        ws = windows(a.rig_log, a.settle, a.rest, a.K_set, a.loop)
    except AnalysisError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not ws:
        print(f"{a.rig_log}: no force window of at least {MIN_PLATEAU:g} s with settled samples")
    for w in ws:
        print(format_window(w))
    return 0


if __name__ == "__main__":
    sys.exit(main())
