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

The rendered impedance per plateau (:func:`impedance`)
------------------------------------------------------
What a hand pushing the end effector feels is the impedance the loop renders, and Table 4
(static) hides its transients.  For each plateau entry above, the Cartesian displacement
e = pos - p_d is compared with the **ideal response** of the requested mass-spring-damper

    M e'' + B_cart e' + K_cart e = F(t)

driven by the run's own force F(t) (both axes), from the measured e and e' = J(q) qdot -
pdot_d at the first sample of the *impedance window* [t0 - ``force.rest``, t_end), with
M the end-effector mass (``M`` of the controller's parameters: the Cartesian inertia of
the point mass, M J^-T J^T J J^-1 = M), K_cart = [[K_clx, K_clxy], [K_clxy, K_cly]] and
B_cart = J(q_d)^-T diag(B_cl1, B_cl2) J(q_d)^-1 at the window's first reference (the full-model
controller's damping; the paper's designs are asked for the same joint dampings).  The
ODE is stepped exactly over each control period (zero-order hold of the mean of the two
samples' forces).

- ``imp_dev_mm``: the largest |e - e_ideal| along the stepped axis over the window (mm),
  ``imp_dev_pct`` the same in % of |``step_mm``|;
- ``K_app``, ``B_app``, ``M_app``: the apparent stiffness (N/m), damping (N s/m) and mass
  (kg) of a least-squares fit, along the stepped axis i over the window, of

      F_i - K_ij e_j - B_ij e'_j = M_app e''_i + B_app e'_i + K_app e_i + c

  (j the other axis; its requested coupling terms moved to the left, so that the ideal
  response itself fits the requested K_ii, B_ii, M: compare with ``K_req``, ``B_req``,
  ``M_req``); e'' by central differences of e' (np.gradient).  Where the window is dominated by
  the spring and the damper (a slow push: e'' small), M is poorly determined and the fit may
  return a negative ``M_app`` (the table's legend says so);
- ``startup``: the window starts before ``scenario.settle`` (the loop still converging from
  its initial state: not the rendered impedance); such entries are kept but left out of the
  sweep rows' maxima (``max_plateau_imp_dev_mm``, ``max_plateau_imp_dev_pct``);
- ``end_stop``: a piston was at an end stop (Table 4's definition, ``metrics.at_end_stops``: within
  ``limits.stop_margin`` of a stroke end) at some period of the impedance window (``stop_s``: for
  how long).  The response then measures the stop as much as the controller: such entries are
  kept, marked (E) in the table, and left out of the sweep rows' maxima too (counted in
  ``n_plateau_imp_end_stop``).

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


# --------------------------------------------------------------------------- the rendered impedance

def _param(p, name: str) -> float:
    from birthsim_models import params
    return float(p[params.INDEX[name]])


def ideal_response(e0, de0, F, dt: float, M: float, K, B) -> np.ndarray:
    """(n, 2) e of M e'' + B e' + K e = F from (e0, de0), F (n, 2) sampled every ``dt``, exact per period.

    The force over each period is the mean of its two samples (held); the state-transition
    and input matrices are the exact ones (matrix exponential of the 4x4 system)."""
    from scipy.linalg import expm
    K, B = np.asarray(K, float), np.asarray(B, float)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-K / M, -B / M]])
    Bu = np.vstack([np.zeros((2, 2)), np.eye(2) / M])
    big = np.zeros((6, 6))                    # expm of [[A, Bu], [0, 0]] gives both (Van Loan)
    big[:4, :4], big[:4, 4:] = A * dt, Bu * dt
    E = expm(big)
    Ad, Bd = E[:4, :4], E[:4, 4:]
    F = np.asarray(F, float)
    Fm = 0.5 * (F + np.vstack([F[1:], F[-1:]]))
    x = np.r_[np.asarray(e0, float), np.asarray(de0, float)]
    out = np.empty((F.shape[0], 2))
    for k in range(F.shape[0]):
        out[k] = x[:2]
        x = Ad @ x + Bd @ Fm[k]
    return out


def apparent_impedance(F, e, de, dt: float, axis: int, K, B) -> dict:
    """``{"K_app", "B_app", "M_app"}``: least squares of the module doc along ``axis`` (0: x, 1: y).

    ``F``, ``e``, ``de``: (n, 2) force, displacement and velocity; ``K``, ``B``: the requested
    2x2 matrices (their coupling terms are moved to the left).  None where fewer than 4 samples."""
    F, e, de = (np.asarray(a, float) for a in (F, e, de))
    if F.shape[0] < 4:
        return {"K_app": None, "B_app": None, "M_app": None}
    i, j = axis, 1 - axis
    dde = np.gradient(de[:, i], dt)
    lhs = F[:, i] - K[i, j] * e[:, j] - B[i, j] * de[:, j]
    A = np.column_stack([e[:, i], de[:, i], dde, np.ones_like(dde)])
    sol, *_ = np.linalg.lstsq(A, lhs, rcond=None)
    return {"K_app": float(sol[0]), "B_app": float(sol[1]), "M_app": float(sol[2])}


def _cartesian_velocity(lib, res, p):
    """(n, 2) J(q) qdot - pdot_d: the measured end-effector velocity error (m/s)."""
    q, qd = res.state("q"), res.state("qdot")
    J = np.asarray(lib.jacobian.batch(q=q, p=p)).reshape(-1, 2, 2)
    return np.einsum("nij,nj->ni", J, qd) - res.inputs.jet[: res.n, :, 1]


def impedance(lib, res, entries: list[dict]) -> list[dict]:
    """The rendered-impedance metrics (module doc) added to each plateau entry of :func:`plateaus`."""
    if not entries:
        return entries
    sc, t = res.scenario, res.t
    p = sc.p_ctl()
    M = _param(p, "M")
    dt = float(sc.dt_control)
    rest = float(sc.force.rest)
    e = res.pos - res.inputs.jet[: res.n, :, 0]
    de = _cartesian_velocity(lib, res, p)
    F = res.inputs.fext[: res.n]
    q_d = L.REF.take(res.inputs.ref[: res.n], ("y_d1", "y_d2"))
    by_index = {pl.index: pl for pl in res.inputs.plateaus}
    from .metrics import at_end_stops
    contact = np.zeros(res.n, bool)
    for v in at_end_stops(res).values():
        contact |= v
    for ent in entries:
        pl = by_index[ent["index"]]
        w = window(t, max(ent["t_step"] - rest, 0.0), pl.t_end)
        keys = ("imp_dev_mm", "imp_dev_pct", "K_app", "B_app", "M_app", "K_req", "B_req", "M_req", "startup")
        ent.update(dict.fromkeys(keys))
        ent["end_stop"] = bool(contact[w].any())
        ent["stop_s"] = float(contact[w].sum() * dt)
        if w.stop - w.start < 4:
            continue
        k = w.start
        Jd = np.asarray(lib.jacobian(q=q_d[k], p=p)).reshape(2, 2)
        Ji = np.linalg.inv(Jd)
        B = Ji.T @ np.diag([pl.B_cl1, pl.B_cl2]) @ Ji
        K = np.array([[pl.K_set_x, pl.K_set_xy], [pl.K_set_xy, pl.K_set_y]])
        ideal = ideal_response(e[k], de[k], F[w], dt, M, K, B)
        i = "xy".index(ent["axis"])
        dev = float(np.max(np.abs(e[w, i] - ideal[:, i])))
        ent["imp_dev_mm"] = 1e3 * dev
        step = ent.get("step_mm")
        ent["imp_dev_pct"] = 100.0 * 1e3 * dev / abs(step) if step else None
        ent.update(apparent_impedance(F[w], e[w], de[w], dt, i, K, B))
        ent["K_req"], ent["B_req"], ent["M_req"] = float(K[i, i]), float(B[i, i]), M
        ent["startup"] = bool(t[w.start] < sc.settle)
    return entries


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
    return {"plateaus": impedance(lib, res, plateaus(lib, res)), "steps": reference_steps(lib, res)}


# --------------------------------------------------------------------------- tables and rows

def _f(v, fmt="8.3f"):
    return f"{v:{fmt}}" if v is not None else f"{'-':>{int(fmt.split('.')[0])}s}"


MASS_NOTE = ("(a negative M_app is the least-squares fit of a window dominated by the spring and the damper: e'' "
             "is small there, so M is poorly determined; not a negative mass)")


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
        lines += [f"\nRendered impedance per disturbance plateau, scenario {name!r} (the response against the ideal "
                  f"M e'' + B e' + K e = F driven by the same force; apparent K, B, M of a least-squares fit along the "
                  f"stepped axis; (s): the window starts before the settle time; (E): a piston at an end stop in "
                  f"the window, not the rendered impedance)",
                  MASS_NOTE,
                  f"{'controller':18s} {'plateau':>8s} {'axis':>4s} {'step mm':>8s} {'dev mm':>7s} {'dev %':>6s} "
                  f"{'K_app N/m':>9s} {'K_req':>7s} {'B_app Ns/m':>10s} {'B_req':>7s} {'M_app kg':>8s} {'M_req':>5s}"]
        for c, e in rows_p:
            if e.get("imp_dev_mm") is None:
                continue
            lines.append(f"{c:18s} {e['index']:5d} {e['direction']:>2s} {e['axis']:>4s} {_f(e['step_mm'], '8.2f')} "
                         f"{_f(e['imp_dev_mm'], '7.3f')} {_f(e['imp_dev_pct'], '6.2f')} {_f(e['K_app'], '9.0f')} "
                         f"{e['K_req']:7.0f} {_f(e['B_app'], '10.1f')} {e['B_req']:7.1f} {_f(e['M_app'], '8.3f')} "
                         f"{e['M_req']:5.2f}{' (s)' if e['startup'] else ''}{' (E)' if e.get('end_stop') else ''}")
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


IMPEDANCE = ("imp_dev_mm", "imp_dev_pct", "K_app", "B_app", "M_app")     # per plateau, in the sweep rows
METRICS = (("overshoot_pct", "overshoot_pct"), ("rise_time_s", "rise_s"), ("settling_time_s", "settling_s"))


def flatten(tr: dict) -> dict:
    """A sweep row's transient columns: per plateau ``pNN_<dir>_<axis>_{overshoot_pct, rise_s, settling_s,
    ss_err_mm, imp_dev_mm, imp_dev_pct, K_app, B_app, M_app}``, per step ``sNN_<signal>_{...}, ss_err_<unit>``,
    and the largest overshoot and settling time over the plateaus and over the steps
    (``max_plateau_overshoot_pct``, ...), and the largest impedance deviation over the plateaus after the
    settle time and without end-stop contact (``max_plateau_imp_dev_mm``, ``max_plateau_imp_dev_pct``; the
    plateaus left out for contact counted in ``n_plateau_imp_end_stop``)."""
    cols = {}
    for e in tr.get("plateaus", []):
        tag = f"p{e['index']:02d}_{e['direction']}_{e['axis']}"
        for k, short in METRICS:
            cols[f"{tag}_{short}"] = e[k]
        cols[f"{tag}_ss_err_mm"] = e["ss_error_mm"]
        for k in IMPEDANCE:
            if k in e:
                cols[f"{tag}_{k}"] = e[k]
    for e in tr.get("steps", []):
        tag = f"s{e['index']:02d}_{e['signal']}"
        for k, short in METRICS:
            cols[f"{tag}_{short}"] = e[k]
        cols[f"{tag}_ss_err_{'mm' if e['unit'] == 'mm' else 'N_per_m'}"] = e["ss_error"]
    for group in ("plateaus", "steps"):
        for k, short in (("overshoot_pct", "overshoot_pct"), ("settling_time_s", "settling_s")):
            v = [e[k] for e in tr.get(group, []) if e[k] is not None]
            cols[f"max_{group[:-1]}_{short}"] = max(v) if v else None
    for k in ("imp_dev_mm", "imp_dev_pct"):
        v = [e[k] for e in tr.get("plateaus", [])
             if e.get(k) is not None and not e.get("startup") and not e.get("end_stop")]
        cols[f"max_plateau_{k}"] = max(v) if v else None
    cols["n_plateau_imp_end_stop"] = sum(bool(e.get("end_stop")) for e in tr.get("plateaus", [])
                                         if e.get("imp_dev_mm") is not None and not e.get("startup"))
    return cols
