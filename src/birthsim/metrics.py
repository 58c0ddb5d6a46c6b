"""What a run shows: tracking errors (Fig. 8) and measured closed-loop stiffness (Table 4, eq. B.1)."""
from __future__ import annotations

import numpy as np

from birthsim_models import controller_table
from birthsim_models import layout as L
from birthsim_models import params as _params

from .sim import Result

SETTLED_TAUS = 3.0   # a plateau is settled this many closed-loop time constants after its force (5 % left)


def tracking(lib, res: Result) -> dict:
    """Cartesian errors after the settling window (mm) and pneumatic stiffness errors (N/m).

    K_pneu is the stiffness the controller tracks (its table entry's ``k_pneu``: eq. (15),
    or eq. (15) with the dead volumes for the full-model controller) of the measured
    pressures and positions with the controller's parameters,
    not a property of the plant, so a sweep over the plant's dead volumes leaves it as
    the controller sees it.
    """
    sc = res.scenario
    keep = res.t >= sc.settle
    e = res.pos[keep] - res.inputs.jet[: res.n, :, 0][keep]
    q = res.state("q")[keep]
    P = res.state("P")[keep]
    K = getattr(lib, controller_table.lookup(res.controller).k_pneu).batch(q=q, P=P, p=sc.p_ctl())
    Kd = L.REF.take(res.inputs.ref[: res.n][keep], ("K_pneud1", "K_pneud2"))
    eK = K - Kd
    rms = lambda a: float(np.sqrt(np.mean(a**2)))
    return {"rms_x_mm": 1e3 * rms(e[:, 0]), "rms_y_mm": 1e3 * rms(e[:, 1]),
            "max_x_mm": 1e3 * float(np.abs(e[:, 0]).max()), "max_y_mm": 1e3 * float(np.abs(e[:, 1]).max()),
            "rms_kpneu1": rms(eK[:, 0]), "rms_kpneu2": rms(eK[:, 1])}


# the end stops by name: (cylinder index in q, stroke parameter, side: +1 at +l/2, -1 at -l/2)
END_STOPS = {"y1_top": (0, "l1", 1), "y1_bottom": (0, "l1", -1), "y2_top": (1, "l2", 1), "y2_bottom": (1, "l2", -1)}
CHAMBERS = ("p1", "n1", "p2", "n2")


def at_end_stops(res: Result) -> dict:
    """``{stop name: (n,) bool}``: each period where the plant's piston is within ``limits.stop_margin`` of that
    stroke end (the plant's strokes l1, l2; the state at the period's start, as logged)."""
    p = res.scenario.p_plant()
    q = res.state("q")
    margin = res.scenario.limits.stop_margin
    out = {}
    for name, (i, stroke, side) in END_STOPS.items():
        half = float(p[_params.INDEX[stroke]]) / 2
        out[name] = q[:, i] >= half - margin if side > 0 else q[:, i] <= -half + margin
    return out


def valve_saturated(res: Result) -> np.ndarray:
    """(n, 4) bool: each period where the controller's request to a valve was clipped by the inverse map,
    |q_req - q_sat| > ctl_aw_q_tol |q_sat| (the anti-windup's test, models/antiwindup.py), chambers in order."""
    tol = float(res.scenario.p_ctl()[_params.INDEX["ctl_aw_q_tol"]])
    q_req, q_sat = res.cols("q_req"), res.cols("q_sat")
    return np.abs(q_req - q_sat) > tol * np.abs(q_sat)


def limits(res: Result) -> dict:
    """Time at each end stop, time each valve saturates, time each force integrator was held (s), and the verdict.

    ``t_<stop>_s`` (``y1_top``: y1 at +l1/2, ...) from :func:`at_end_stops`; ``stop_share``: the share of the run
    with any piston at a stop; ``t_sat_<chamber>_s`` and ``t_sat_any_s`` from :func:`valve_saturated`;
    ``t_aw1_s``, ``t_aw2_s``: the anti-windup held cylinder i's force integrator (layout ``aw``);
    ``stop_report``: None, or the sentence that reports a run at a stop longer than ``limits.stop_share_max`` of
    its time (the run is still ``ok``: it finished; this says its numbers are those of a piston on its stop).
    """
    dt = res.scenario.dt_control
    n = max(res.n, 1)
    stops = at_end_stops(res)
    sat = valve_saturated(res)
    aw = res.cols("aw")
    out = {f"t_{k}_s": float(v.sum() * dt) for k, v in stops.items()}
    anywhere = np.zeros(res.n, bool)
    for v in stops.values():
        anywhere |= v
    share = float(anywhere.sum() / n)
    out["stop_share"] = share
    out.update({f"t_sat_{c}_s": float(sat[:, j].sum() * dt) for j, c in enumerate(CHAMBERS)})
    out["t_sat_any_s"] = float(sat.any(axis=1).sum() * dt)
    out.update({f"t_{e}_s": float((L.AW.take(aw, e) != 0).sum() * dt) for e in L.AW.names})
    cap = res.scenario.limits.stop_share_max
    worst = max(stops, key=lambda k: stops[k].sum())
    t_worst = out[f"t_{worst}_s"]
    out["stop_report"] = (f"at an end stop {100 * share:.1f} % of the run (above limits.stop_share_max = "
                          f"{100 * cap:g} %; most at {worst}: {t_worst:.2f} s in total)") if share > cap else None
    out["track_report"] = track_report(res)
    return out


def track_report(res: Result) -> str | None:
    """None, or the sentence that reports a run without external force as not tracking: its rms Cartesian
    error after ``scenario.settle`` (as :func:`tracking`'s ``rms_x_mm``, ``rms_y_mm``) above
    ``limits.track_rms_max`` on x or y.  A run with a force is displaced on purpose (its compliance): not
    judged here.  The run is still ``ok`` (it finished); this says its numbers are not those of tracking."""
    sc = res.scenario
    if np.any(res.inputs.fext[: res.n] != 0):
        return None
    keep = res.t >= sc.settle
    if not keep.any():
        return None
    e = res.pos[keep] - res.inputs.jet[: res.n, :, 0][keep]
    rms = np.sqrt(np.mean(e**2, axis=0))
    cap = sc.limits.track_rms_max
    over = [f"rms {ax} {1e3 * rms[i]:.1f} mm" for i, ax in enumerate("xy") if rms[i] > cap]
    return f"{', '.join(over)} > limits.track_rms_max = {1e3 * cap:g} mm" if over else None


def stiffness(res: Result) -> list[dict]:
    """One entry per disturbance plateau: eq. (B.1) on the plateau's measurement window.

    K_meas = mean(F) / mean(displacement from the reference), per loaded axis; the error
    is (K_meas - K_set) / K_set in percent.  Axes not loaded are null.

    ``K_rest_*`` / ``err_rest_*_pct`` read eq. (B.1) as its text intends, the displacement
    *due to the force*: from the mean position over the window just before that axis's force
    ramps up (``scenario.force.rest``), so that a static offset (gravity
    the loop does not cancel, a pressure sensor's offset) is not counted as a stiffness
    error.  Where the other axis's force is on in that window (x in scenario 7.2), a change
    of the cross-coupling between the two windows counts in it.

    ``tau_s`` is the slower joint's closed-loop time constant B_cl_i / K_cl_i (the
    quasi-static response of eqs. 60-62) and ``settled`` says whether the window starts
    at least SETTLED_TAUS tau after the force is fully applied; an unsettled entry measures the
    response's settling as much as its stiffness.

    ``end_stop`` says whether a piston was at an end stop (:func:`at_end_stops`) at any period from
    the plateau's force being fully applied to the end of its window (``stop_s``: for how long):
    such an entry measures the stop as much as the controller, and is not a valid stiffness
    (Table 4 marks it, the sweeps' summaries leave it out).

    ``sat_s`` is the time any valve saturated in the plateau's measurement window (:func:`valve_saturated`,
    the test of the run's ``t_sat_any_s``), and ``saturated`` says it exceeds ``limits.sat_share_max`` of
    that window: the loop was clipping a valve (an oscillation the valves cannot feed), so eq. (B.1)
    over the window measures that, not the stiffness; such an entry is marked (S) in Table 4 and left
    out of the sweeps' summaries like an end-stop one.
    """
    from .transients import window
    out = []
    t = res.t
    stops = at_end_stops(res)
    contact = np.zeros(res.n, bool)
    for v in stops.values():
        contact |= v
    sat = valve_saturated(res).any(axis=1)
    dt = res.scenario.dt_control
    for pl in res.inputs.plateaus:
        w = window(t, pl.t_start, pl.t_end)
        if w.start >= w.stop:
            continue
        d = res.pos[w] - res.inputs.jet[: res.n, :, 0][w]
        F = res.inputs.fext[: res.n][w]
        K_cl = L.GAINS.take(L.LOG.take(res.log[w.start], "gains"), "K_cl")      # the window's first sample
        tau = float(max(pl.B_cl1 / K_cl[0], pl.B_cl2 / K_cl[1]))
        entry = {"index": pl.index, "direction": pl.direction, "t_start": pl.t_start, "t_end": pl.t_end,
                 "tau_s": tau, "settled": bool(pl.t_start - pl.t_on >= SETTLED_TAUS * tau),
                 "end_stop": bool(contact[window(t, pl.t_on, pl.t_end)].any()),
                 "stop_s": float(contact[window(t, pl.t_on, pl.t_end)].sum() * dt),
                 "saturated": bool(sat[w].sum() > res.scenario.limits.sat_share_max * (w.stop - w.start)),
                 "sat_s": float(sat[w].sum() * dt),
                 "K_set_x": pl.K_set_x, "K_set_y": pl.K_set_y, "B_cl1": pl.B_cl1, "B_cl2": pl.B_cl2,
                 "F_x": float(F[:, 0].mean()), "F_y": float(F[:, 1].mean()),
                 "dx_mm": 1e3 * float(d[:, 0].mean()), "dy_mm": 1e3 * float(d[:, 1].mean())}
        for ax, i in (("x", 0), ("y", 1)):
            rest = pl.rest_x if ax == "x" else pl.rest_y
            wr = window(t, rest[0], rest[1]) if rest else slice(0, 0)
            if ax in pl.direction:
                Kset = pl.K_set_x if ax == "x" else pl.K_set_y
                K = float(F[:, i].mean() / d[:, i].mean())
                entry[f"K_meas_{ax}"] = K
                entry[f"err_{ax}_pct"] = 100.0 * (K - Kset) / Kset
                if wr.start < wr.stop:
                    Kr = float(F[:, i].mean() / (res.pos[w, i].mean() - res.pos[wr, i].mean()))
                    entry[f"K_rest_{ax}"], entry[f"err_rest_{ax}_pct"] = Kr, 100.0 * (Kr - Kset) / Kset
                else:
                    entry[f"K_rest_{ax}"] = entry[f"err_rest_{ax}_pct"] = None
            else:
                entry[f"K_meas_{ax}"] = entry[f"err_{ax}_pct"] = None
                entry[f"K_rest_{ax}"] = entry[f"err_rest_{ax}_pct"] = None
        out.append(entry)
    return out


def expected_positions(lib, res: Result):
    """Eq. (68): joint and Cartesian positions expected from the set stiffnesses.

    y_iexp = y_di + F_ei / K_cli with F_e = J^T (F_ex, F_ey) (eq. 66) at the reference,
    x_cexp = x_cd + F_ex / K_clx, y_cexp = y_cd + F_ey / K_cly (K_cart^-1 F for a full K_cart).
    """
    p = res.scenario.p_ctl()
    n = res.n
    ref = res.inputs.ref[:n]
    q_d = L.REF.take(ref, ("y_d1", "y_d2"))
    J = lib.jacobian.batch(q=q_d, p=p)
    F = res.inputs.fext[:n]
    Fe = np.einsum("nij,ni->nj", J, F)                      # J^T F
    K_cl = L.GAINS.take(res.cols("gains"), "K_cl")
    y_exp = q_d + Fe / K_cl
    return y_exp, expected_cartesian(res, slice(0, n))


def expected_cartesian(res: Result, rows: slice) -> np.ndarray:
    """Eq. (68)'s Cartesian part on the samples ``rows``: (x_cexp, y_cexp) = (x_cd, y_cd) + K_cart^-1 F.

    Sample by sample, so a window of a run gives the rows of the whole run's
    :func:`expected_positions` (the metrics of a plateau read only its window)."""
    sched = res.inputs.sched[rows]
    F = res.inputs.fext[rows]
    Kx, Ky, Kxy = (L.SCHED.take(sched, k) for k in ("K_clx", "K_cly", "K_clxy"))
    K_cart = np.stack([np.stack([Kx, Kxy], -1), np.stack([Kxy, Ky], -1)], -2)     # (k, 2, 2), symmetric
    return res.inputs.jet[rows, :, 0] + np.linalg.solve(K_cart, F[..., None])[..., 0]
