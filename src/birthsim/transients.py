"""Transient metrics: overshoot, 2 % settling time, rise time and steady-state error of a run's
responses, per disturbance plateau and per reference step.

The one definition (:func:`step_response`)
------------------------------------------
A response y(t), sampled, to a change of its input that starts at t0, observed until t_end:

- y0, the **initial value**: given (the mean of y over a window just before t0);
- y_f, the **final value**: the mean of y over the *final window* [t_end - w_f, t_end);
- the **step** Delta = y_f - y0 (metrics are None when |Delta| is below the context's least step);
- the **normalised response** u(t) = (y(t) - y0) / Delta for t0 <= t < t_end;
- **overshoot** (%) = 100 max(0, max u - 1): how far the response goes beyond its final value,
  in percent of the step (0 for a monotone response);
- **rise time** (s) = t_90 - t_10, the first instants at which u reaches 0.1 and 0.9 (linear
  interpolation between samples; None if u never reaches 0.9);
- **settling time** (s) = t_s - t0, t_s the instant after which |u - 1| <= 0.02 (the 2 % band
  around the final value) holds until t_end (interpolated at the last exit from the band);
  measured from the *start* of the input's change, so a ramped input's own duration is in it;
  None if the last sample is outside the band (not settled within the window);
- **steady-state error** = y_f - target, in y's unit, target being what the loop is asked to
  reach (below).

The final value is measured, not assumed: a response still drifting inside the final window
has that window's mean as its final value (its settling time then reads as the time it came
within 2 % of that mean); the windows are eq. (B.1)'s (1 s in scenario 7.2) and
:data:`FINAL_WINDOW_S`.

Per disturbance plateau (:func:`plateaus`)
------------------------------------------
Each plateau (``signals.Plateau``: 7.2's plateaus, 8.2's pushes) starts with a force change that
ramps over ``force.ramp`` from t0 = t_on - ramp.  For each axis whose force changes there by at
least :data:`FORCE_STEP_MIN` (the y-only plateau: F_ey on; the two-axis one: F_ex on; the
x-only one: F_ey off), y is that axis's displacement from the reference, x_c - x_cd or
y_c - y_cd (reported in mm); y0 its mean over [t0 - ``force.rest``, t0); the final window the
plateau's eq. (B.1) window [t_start, t_end); the target the displacement eq. (68) expects,
the mean of K_cart^-1 F over that window.  The steady-state error is then the stiffness error
as a length (mm).

Per reference step (:func:`reference_steps`)
--------------------------------------------
A reference signal r (x_cd, y_cd, K_pneud1, K_pneud2) *holds* where its rate stays below
:data:`FLAT_SPEED` (positions) or :data:`FLAT_K_RATE` (stiffnesses) for at least
:data:`HOLD_MIN_S`; a *step* is the move between two consecutive holds whose levels differ by at
least :data:`STEP_MIN_POS` / :data:`STEP_MIN_K`.  t0 is the end of the first hold (the move
starts), t_end the end of the second; y is the measured signal (x_c, y_c in mm; K_pneu of the
controller's eq. 15 in N/m), y0 its mean over the last ``w`` of the first hold and the final
window the last ``w`` of the second, w = min(:data:`FINAL_WINDOW_S`, half the shorter hold);
the target is the second hold's level.  Only moves that start at or after ``scenario.settle``
count (the start from rest is not a step response).  The reference's own move time (t0 to the
second hold) is reported as ``move_s``: the settling time includes it.
"""
from __future__ import annotations

import math

import numpy as np

from birthsim_models import controller_table
from birthsim_models import layout as L

BAND = 0.02                  # the settling band: 2 % of the step around the final value (the usual definition)
RISE = (0.1, 0.9)            # the rise time runs from 10 % to 90 % of the step (the usual definition)
FORCE_STEP_MIN = 1.0         # N: a smaller force change starts no transient worth reading (sensor-level forces)  [own]
DISP_STEP_MIN = 1e-4         # m: a smaller displacement step (0.1 mm, 50 N on 5e5 N/m) is not normalised  [own]
FLAT_SPEED = 1e-4            # m/s: a reference slower than 0.1 mm/s holds; 40 times below the slowest built-in
                             # motion (tracking's vx = 4 mm/s), so no built-in path reads as held  [own]
FLAT_K_RATE = 10.0           # N/(m s): K_pneud holds below it; a 3000 N/m tanh step of tau = 0.3 s (tracking)
                             # gets there 1.1 s after its centre  [own]
HOLD_MIN_S = 0.5             # s: a shorter hold is part of a move (the paper's slowest B_cl/K_cl is 0.67 s)  [own]
STEP_MIN_POS = 1e-3          # m: a smaller position step is within the tracking error (Fig. 8: about 1 mm)  [own]
STEP_MIN_K = 50.0            # N/m: a smaller stiffness step is within the K_pneu tracking error (tables: 3-12 N/m rms)
FINAL_WINDOW_S = 0.5         # s: the final (and initial) window of a reference step, at most half a hold  [own]


# --------------------------------------------------------------------------- the definition

def window(t: np.ndarray, lo: float, hi: float, closed: str = "left") -> slice:
    """The samples of the increasing time vector ``t`` in [lo, hi) (``closed="right"``: (lo, hi]) as a slice.

    The same samples as the mask ``(t >= lo) & (t < hi)`` (or ``(t > lo) & (t <= hi)``), found
    by bisection instead of a pass over the whole run: a plateau's windows are a small part of it.
    """
    side = "left" if closed == "left" else "right"
    a, b = np.searchsorted(t, (lo, hi), side=side)
    return slice(int(a), int(max(a, b)))


def _crossing(t, u, i, level):
    """The instant between samples i - 1 and i at which u crosses ``level`` (linear interpolation)."""
    if i == 0:
        return float(t[0])
    u0, u1 = u[i - 1], u[i]
    return float(t[i - 1] + (level - u0) / (u1 - u0) * (t[i] - t[i - 1])) if u1 != u0 else float(t[i])


def step_response(t, y, t0: float, t_end: float, y0: float, final_window: float, target: float | None = None,
                  min_step: float = 0.0) -> dict:
    """Overshoot (%), rise time (s), 2 % settling time (s) and steady-state error of one response (module doc).

    ``t``, ``y``: the samples, ``t`` increasing (a run's time); the response is read on
    t0 <= t < t_end, its final value over [t_end - final_window, t_end).  Returns ``step``, ``final``,
    ``overshoot_pct``, ``rise_time_s``, ``settling_time_s``, ``ss_error`` (None where undefined).
    """
    t, y = np.asarray(t, float), np.asarray(y, float)
    w = window(t, t0, t_end)
    fw = window(t, t_end - final_window, t_end)
    out = {"step": None, "final": None, "overshoot_pct": None, "rise_time_s": None, "settling_time_s": None,
           "ss_error": None}
    if w.start >= w.stop or fw.start >= fw.stop:
        return out
    y_f = float(np.mean(y[fw]))
    out["final"] = y_f
    out["step"] = y_f - y0
    if target is not None:
        out["ss_error"] = y_f - float(target)
    if not abs(y_f - y0) > min_step or not math.isfinite(y_f):
        return out
    tw, u = t[w], (y[w] - y0) / (y_f - y0)
    out["overshoot_pct"] = 100.0 * max(0.0, float(np.max(u)) - 1.0)
    hit = [np.flatnonzero(u >= lev) for lev in RISE]
    if hit[0].size and hit[1].size:
        out["rise_time_s"] = _crossing(tw, u, int(hit[1][0]), RISE[1]) - _crossing(tw, u, int(hit[0][0]), RISE[0])
    outside = np.flatnonzero(np.abs(u - 1.0) > BAND)
    if outside.size == 0:
        out["settling_time_s"] = 0.0
    elif outside[-1] < u.size - 1:
        k = int(outside[-1]) + 1                      # first sample of the final stay in the band
        edge = 1.0 + BAND * np.sign(u[k - 1] - 1.0)
        out["settling_time_s"] = _crossing(tw, u, k, edge) - float(t0)
    return out


# --------------------------------------------------------------------------- plateaus

def plateaus(lib, res) -> list[dict]:
    """One entry per disturbance plateau and stepped axis (module doc); [] without plateaus."""
    from .metrics import expected_cartesian
    sc, t, n = res.scenario, res.t, res.n
    if not res.inputs.plateaus or n == 0:
        return []
    ramp, rest = float(sc.force.ramp), float(sc.force.rest)
    F = res.inputs.fext[:n]
    jet = res.inputs.jet[:n, :, 0]
    d = res.pos - jet
    out = []
    for pl in res.inputs.plateaus:
        if pl.t_end > t[-1] + 1e-12:
            continue
        t0 = pl.t_on - ramp
        pre = window(t, max(t0 - rest, 0.0), t0)
        fin = window(t, pl.t_start, pl.t_end)
        if pre.start >= pre.stop or fin.start >= fin.stop:
            continue
        d_exp = None
        for i, ax in enumerate("xy"):
            dF = float(F[fin, i].mean() - F[pre, i].mean())
            if abs(dF) < FORCE_STEP_MIN:
                continue
            if d_exp is None:                 # eq. (68) on the final window only
                d_exp = expected_cartesian(res, fin) - jet[fin]
            r = step_response(t, d[:, i], t0, pl.t_end, float(d[pre, i].mean()), pl.t_end - pl.t_start,
                              float(d_exp[:, i].mean()), DISP_STEP_MIN)
            mm = lambda v: None if v is None else 1e3 * v      # noqa: E731
            out.append({"index": pl.index, "direction": pl.direction, "axis": ax, "t_step": float(t0),
                        "ramp_s": ramp, "dF_N": dF, "step_mm": mm(r["step"]),
                        "overshoot_pct": r["overshoot_pct"], "rise_time_s": r["rise_time_s"],
                        "settling_time_s": r["settling_time_s"], "ss_error_mm": mm(r["ss_error"])})
    return out


# --------------------------------------------------------------------------- reference steps

def holds(r: np.ndarray, rate: np.ndarray, dt: float, flat: float, min_s: float = HOLD_MIN_S) -> list[tuple]:
    """[(i_start, i_end)) of the maximal runs of samples with |rate| <= flat lasting at least ``min_s``."""
    f = np.abs(np.asarray(rate, float)) <= flat
    edges = np.flatnonzero(np.diff(np.r_[0, f.astype(int), 0]))
    runs = list(zip(edges[::2], edges[1::2], strict=True))
    return [(int(a), int(b)) for a, b in runs if (b - a) * dt >= min_s]


def _signals(lib, res):
    """(name, unit, scale to the reported unit, reference, its rate, measured, flat rate, least step) per signal.

    The measured signal is a function of no arguments: the controller's K_pneu (eq. 15) over the
    whole run is evaluated once, and only if a stiffness reference steps."""
    n = res.n
    jet = res.inputs.jet[:n]
    ref = res.inputs.ref[:n]
    K = []

    def k_pneu(j):
        if not K:
            K.append(getattr(lib, controller_table.lookup(res.controller).k_pneu).batch(
                q=res.state("q"), P=res.state("P"), p=res.scenario.p_ctl()))
        return K[0][:, j - 1]

    out = [(nm, "mm", 1e3, jet[:, i, 0], jet[:, i, 1], lambda i=i: res.pos[:, i], FLAT_SPEED, STEP_MIN_POS)
           for i, nm in enumerate(("x_c", "y_c"))]
    for j in (1, 2):
        out.append((f"K_pneu{j}", "N/m", 1.0, L.REF.take(ref, f"K_pneud{j}"), L.REF.take(ref, f"dK_pneud{j}"),
                    lambda j=j: k_pneu(j), FLAT_K_RATE, STEP_MIN_K))
    return out


def reference_steps(lib, res) -> list[dict]:
    """One entry per step of a reference signal (module doc); [] when no signal steps."""
    sc, t, n = res.scenario, res.t, res.n
    if n < 2:
        return []
    dt = float(sc.dt_control)
    out = []
    for name, unit, scale, r, rate, measured, flat, least in _signals(lib, res):
        hs = holds(r, rate, dt, flat)
        k = 0
        for (a0, a1), (b0, b1) in zip(hs[:-1], hs[1:], strict=True):
            t0 = float(t[a1 - 1])                       # the first hold's last instant: the move starts after it
            lev0, lev1 = float(r[a1 - 1]), float(r[b1 - 1])
            if t0 < sc.settle or abs(lev1 - lev0) < least:
                continue
            y = measured()
            w = min(FINAL_WINDOW_S, 0.5 * (a1 - a0) * dt, 0.5 * (b1 - b0) * dt)
            pre = window(t, t0 - w, t0, closed="right")
            t_end = float(t[b1 - 1]) + dt
            res_ = step_response(t, y, t0, t_end, float(y[pre].mean()), w, lev1, 0.0)
            sc_ = lambda v, s=scale: None if v is None else s * v     # noqa: E731
            out.append({"signal": name, "index": k, "unit": unit, "t_step": t0, "move_s": float(t[b0]) - t0,
                        "from": scale * lev0, "to": scale * lev1, "step": sc_(res_["step"]),
                        "overshoot_pct": res_["overshoot_pct"], "rise_time_s": res_["rise_time_s"],
                        "settling_time_s": res_["settling_time_s"], "ss_error": sc_(res_["ss_error"])})
            k += 1
    return out


def of(lib, res) -> dict:
    """``{"plateaus": [...], "steps": [...]}`` of a run (summary.json's ``transients``)."""
    return {"plateaus": plateaus(lib, res), "steps": reference_steps(lib, res)}


# --------------------------------------------------------------------------- tables and rows

def _f(v, fmt="8.3f"):
    return f"{v:{fmt}}" if v is not None else f"{'-':>{int(fmt.split('.')[0])}s}"


def table(entries: dict, name: str) -> str:
    """The transient tables of one scenario (``entries``: controller -> summary entry with ``transients``)."""
    lines = []
    rows_p = [(c, e) for c, ent in entries.items() for e in (ent.get("transients") or {}).get("plateaus", [])]
    rows_s = [(c, e) for c, ent in entries.items() for e in (ent.get("transients") or {}).get("steps", [])]
    if rows_p:
        lines += [f"\nTransients per disturbance plateau, scenario {name!r} (displacement along the stepped axis; "
                  f"from the start of the force ramp; 2 % band; ss error against eq. 68)",
                  f"{'controller':18s} {'plateau':>8s} {'axis':>4s} {'dF N':>8s} {'step mm':>8s} {'overshoot %':>11s} "
                  f"{'rise s':>8s} {'settle s':>8s} {'ss err mm':>9s}"]
        for c, e in rows_p:
            lines.append(f"{c:18s} {e['index']:5d} {e['direction']:>2s} {e['axis']:>4s} {e['dF_N']:8.1f} "
                         f"{_f(e['step_mm'], '8.2f')} {_f(e['overshoot_pct'], '11.2f')} {_f(e['rise_time_s'])} "
                         f"{_f(e['settling_time_s'])} {_f(e['ss_error_mm'], '9.3f')}")
    if rows_s:
        lines += [f"\nTransients per reference step, scenario {name!r} (from the start of the reference's move; "
                  f"2 % band; ss error against the new level)",
                  f"{'controller':18s} {'signal':>8s} {'step':>4s} {'t s':>7s} {'from':>9s} {'to':>9s} {'unit':>4s} "
                  f"{'move s':>7s} {'overshoot %':>11s} {'rise s':>8s} {'settle s':>8s} {'ss err':>9s}"]
        for c, e in rows_s:
            lines.append(f"{c:18s} {e['signal']:>8s} {e['index']:4d} {e['t_step']:7.2f} {e['from']:9.2f} "
                         f"{e['to']:9.2f} {e['unit']:>4s} {e['move_s']:7.3f} {_f(e['overshoot_pct'], '11.2f')} "
                         f"{_f(e['rise_time_s'])} {_f(e['settling_time_s'])} {_f(e['ss_error'], '9.3f')}")
    return "\n".join(lines)


METRICS = (("overshoot_pct", "overshoot_pct"), ("rise_time_s", "rise_s"), ("settling_time_s", "settling_s"))


def flatten(tr: dict) -> dict:
    """A sweep row's transient columns: per plateau ``pNN_<dir>_<axis>_{overshoot_pct, rise_s, settling_s,
    ss_err_mm}``, per step ``sNN_<signal>_{...}, ss_err_<unit>``, and the largest overshoot and settling
    time over the plateaus and over the steps (``max_plateau_overshoot_pct``, ...)."""
    cols = {}
    for e in tr.get("plateaus", []):
        tag = f"p{e['index']:02d}_{e['direction']}_{e['axis']}"
        for k, short in METRICS:
            cols[f"{tag}_{short}"] = e[k]
        cols[f"{tag}_ss_err_mm"] = e["ss_error_mm"]
    for e in tr.get("steps", []):
        tag = f"s{e['index']:02d}_{e['signal']}"
        for k, short in METRICS:
            cols[f"{tag}_{short}"] = e[k]
        cols[f"{tag}_ss_err_{'mm' if e['unit'] == 'mm' else 'N_per_m'}"] = e["ss_error"]
    for group in ("plateaus", "steps"):
        for k, short in (("overshoot_pct", "overshoot_pct"), ("settling_time_s", "settling_s")):
            v = [e[k] for e in tr.get(group, []) if e[k] is not None]
            cols[f"max_{group[:-1]}_{short}"] = max(v) if v else None
    return cols
