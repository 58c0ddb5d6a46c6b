"""What each key of a run's ``summary.json`` means, with its unit: one table, written into every
``summary.json`` (its ``units`` entry: key -> unit) and into ``docs/outputs.md``::

    python -m birthsim.outputs > docs/outputs.md       # regenerate the page after a change here

Keys are the leaf names of the summary (each means one thing wherever it appears);
controller and scenario names are the summary's structure, not keys of this table.  A key
that a new metric adds must be added here too: ``tests/test_consistency.py`` refuses a
summary with a key this table does not know.
"""
from __future__ import annotations

import sys

from birthsim_models import controller_table

# key -> (unit, meaning); "-": dimensionless or not a quantity
SUMMARY: dict[str, tuple[str, str]] = {
    # structure
    "scenarios": ("-", "per scenario, per controller: the entries below for that run"),
    "provenance": ("-", "per scenario, what the run was (settings after overrides, parameter vectors with names "
                        "and units, valve maps, library, versions, command line): birthsim.record.run_record"),
    "units": ("-", "the units of a controller's entry, nested as it: tracking, stiffness, then its own keys"),
    "tracking": ("-", "tracking errors after the settling window (null for a run with disturbance plateaus in the "
                      "per-controller summary)"),
    "stiffness": ("-", "one entry per disturbance plateau, eq. (B.1) (Table 4)"),
    # a run
    "sensors": ("-", "what the controllers saw: ideal (the exact state) or rig (sensors and estimator)"),
    "valve_maps": ("-", "the valve maps of the run: plant (the plant's valves) and controller (the map it inverts)"),
    "plant": ("-", "in valve_maps: the plant's map"),
    "controller": ("-", "in valve_maps: the controller's map"),
    "file": ("-", "the map's file"),
    "sha256": ("-", "SHA-256 of the map's file"),
    "voltages": ("-", "number of voltages of the map's grid"),
    "pressures": ("-", "number of pressures of the map's grid"),
    "U_range_V": ("V", "[first, last] voltage of the map's grid"),
    "P_range_Pa": ("Pa", "[first, last] absolute pressure of the map's grid"),
    "status": ("-", "ok, diverged, out of the model, or (imex) stopped, friction mode too fast for the imex step"),
    "message": ("-", "why a run did not finish: the time, the state and the bound (status not ok)"),
    "warnings": ("-", "what the run was warned of before it started: one line per static load the [load] check "
                      "found infeasible with check = \"warn\" (birthsim.feasibility.check_load)"),
    "sim_time_s": ("s", "simulated time (summed over the scenarios in the per-controller summary)"),
    "wall_time_s": ("s", "wall-clock time of the simulation (summed likewise)"),
    # tracking (metrics.tracking)
    "rms_x_mm": ("mm", "rms of x_c - x_cd after the settling window"),
    "rms_y_mm": ("mm", "rms of y_c - y_cd after the settling window"),
    "max_x_mm": ("mm", "largest |x_c - x_cd| after the settling window"),
    "max_y_mm": ("mm", "largest |y_c - y_cd| after the settling window"),
    "rms_kpneu1": ("N/m", "rms of K_pneu1 - K_pneud1 (the stiffness the controller tracks, eq. 15)"),
    "rms_kpneu2": ("N/m", "rms of K_pneu2 - K_pneud2"),
    # stiffness (metrics.stiffness)
    "index": ("-", "plateau number, from 0, in time order"),
    "direction": ("-", "loaded axes: x, y or xy (Table 4's rows)"),
    "t_start": ("s", "start of the plateau's eq. (B.1) window"),
    "t_end": ("s", "end of the window"),
    "tau_s": ("s", "slower joint's closed-loop time constant B_cl_i / K_cl_i"),
    "settled": ("-", "the window starts at least 3 tau after the force is fully applied"),
    "K_set_x": ("N/m", "requested Cartesian stiffness along x (K_clx)"),
    "K_set_y": ("N/m", "requested Cartesian stiffness along y (K_cly)"),
    "B_cl1": ("N s/m", "requested damping, cylinder 1"),
    "B_cl2": ("N s/m", "requested damping, cylinder 2"),
    "F_x": ("N", "mean F_ex over the window"),
    "F_y": ("N", "mean F_ey over the window"),
    "dx_mm": ("mm", "mean x_c - x_cd over the window"),
    "dy_mm": ("mm", "mean y_c - y_cd over the window"),
    "K_meas_x": ("N/m", "F_x / dx (eq. B.1); null when x is not loaded"),
    "K_meas_y": ("N/m", "F_y / dy (eq. B.1); null when y is not loaded"),
    "err_x_pct": ("%", "(K_meas_x - K_set_x) / K_set_x"),
    "err_y_pct": ("%", "(K_meas_y - K_set_y) / K_set_y"),
    "K_rest_x": ("N/m", "F_x over the displacement from the rest position before F_ex ramps up"),
    "K_rest_y": ("N/m", "F_y over the displacement from the rest position before F_ey ramps up"),
    "err_rest_x_pct": ("%", "(K_rest_x - K_set_x) / K_set_x"),
    "err_rest_y_pct": ("%", "(K_rest_y - K_set_y) / K_set_y"),
    # end stops and saturation (metrics.limits, metrics.stiffness; scenario table [limits])
    "end_stop": ("-", "a piston was within limits.stop_margin of a stroke end during the plateau (from its force "
                      "fully applied to the end of its window): not a valid stiffness, marked (E) in Table 4; in "
                      "transients: during its impedance window, marked (E) in the rendered-impedance table and "
                      "left out of max_plateau_imp_dev_mm"),
    "stop_s": ("s", "time a piston was at an end stop during the plateau (in transients: during its impedance "
                    "window)"),
    "saturated": ("-", "a valve saturated (the t_sat_* test) for more than limits.sat_share_max of the plateau's "
                       "window: not a valid stiffness, marked (S) in Table 4"),
    "sat_s": ("s", "time at least one valve's request was clipped during the plateau's window"),
    "limits": ("-", "per run: time at each end stop, time each valve saturated, time each force integrator was held"),
    "t_y1_top_s": ("s", "time y1 was within limits.stop_margin of +l1/2"),
    "t_y1_bottom_s": ("s", "time y1 was within limits.stop_margin of -l1/2"),
    "t_y2_top_s": ("s", "time y2 was within limits.stop_margin of +l2/2"),
    "t_y2_bottom_s": ("s", "time y2 was within limits.stop_margin of -l2/2"),
    "stop_share": ("-", "share of the run with a piston at an end stop"),
    "t_sat_p1_s": ("s", "time valve P1's request was clipped by the inverse map (|q_req - q_sat| > ctl_aw_q_tol "
                        "|q_sat|)"),
    "t_sat_n1_s": ("s", "likewise, valve N1"),
    "t_sat_p2_s": ("s", "likewise, valve P2"),
    "t_sat_n2_s": ("s", "likewise, valve N2"),
    "t_sat_any_s": ("s", "time at least one valve's request was clipped"),
    "t_aw1_s": ("s", "time cylinder 1's force integrator (xi2) was held by the anti-windup (models/antiwindup.py)"),
    "t_aw2_s": ("s", "time cylinder 2's force integrator (xi1) was held"),
    "stop_report": ("-", "null, or why the run is reported beside its status: at an end stop for more than "
                         "limits.stop_share_max of its time (the status stays ok and the exit status 0: the run "
                         "finished)"),
    "track_report": ("-", "null, or why the run is reported beside its status: without external force, its rms "
                          "error after scenario.settle above limits.track_rms_max on x or y (not tracking; the "
                          "status stays ok and the exit status 0: the run finished)"),
    # transients (birthsim.transients: definitions there)
    "transients": ("-", "per scenario and controller: step responses per disturbance plateau and per reference step"),
    "plateaus": ("-", "in transients: one entry per force change of a disturbance plateau"),
    "steps": ("-", "in transients: one entry per reference step (a move between two holds)"),
    "axis": ("-", "the axis whose displacement responds (x or y)"),
    "ramp_s": ("s", "length of the force's ramp"),
    "dF_N": ("N", "the force change"),
    "step": ("-", "the response's step (its final minus its initial value), in the signal's unit"),
    "step_mm": ("mm", "the displacement's step"),
    "overshoot_pct": ("%", "the peak beyond the final value, in % of the step"),
    "rise_time_s": ("s", "10 % to 90 % of the step"),
    "settling_time_s": ("s", "from the start of the input change until the response stays within 2 % of the step"),
    "ss_error": ("-", "final value minus the target, in the signal's unit"),
    "ss_error_mm": ("mm", "final displacement minus the one eq. (68) expects"),
    "imp_dev_mm": ("mm", "largest |e - e_ideal| along the stepped axis: the response against the ideal "
                           "M e'' + B_cart e' + K_cart e = F driven by the same force (birthsim.transients)"),
    "imp_dev_pct": ("%", "imp_dev_mm in % of |step_mm|"),
    "K_app": ("N/m", "apparent stiffness along the stepped axis: least-squares fit of the response"),
    "B_app": ("N*s/m", "apparent damping along the stepped axis: least-squares fit of the response"),
    "M_app": ("kg", "apparent mass along the stepped axis: least-squares fit of the response"),
    "K_req": ("N/m", "requested stiffness along the stepped axis (K_cart's diagonal entry)"),
    "B_req": ("N*s/m", "requested damping along the stepped axis (B_cart = J^-T diag(B_cl1, B_cl2) J^-1, diagonal "
                       "entry)"),
    "M_req": ("kg", "requested (the model's) end-effector mass M"),
    "startup": ("-", "the impedance window starts before scenario.settle (kept, left out of the maxima)"),
    "signal": ("-", "the reference signal that steps"),
    "unit": ("-", "the signal's unit"),
    "t_step": ("s", "start of the reference move"),
    "move_s": ("s", "duration of the reference move"),
    "from": ("-", "the level before the move, in the signal's unit"),
    "to": ("-", "the level after the move, in the signal's unit"),
}


TRACKING = ("rms_x_mm", "rms_y_mm", "max_x_mm", "max_y_mm", "rms_kpneu1", "rms_kpneu2")
STIFFNESS = ("index", "direction", "t_start", "t_end", "tau_s", "settled", "end_stop", "stop_s", "saturated", "sat_s",
             "K_set_x", "K_set_y", "B_cl1", "B_cl2", "F_x", "F_y", "dx_mm", "dy_mm", "K_meas_x", "K_meas_y",
             "err_x_pct", "err_y_pct", "K_rest_x", "K_rest_y", "err_rest_x_pct", "err_rest_y_pct")
VALVE_MAP = ("file", "sha256", "voltages", "pressures", "U_range_V", "P_range_Pa")
ENTRY = ("sensors", "status", "stop_report", "sim_time_s", "wall_time_s", "warnings", "track_report")
LIMITS = ("t_y1_top_s", "t_y1_bottom_s", "t_y2_top_s", "t_y2_bottom_s", "stop_share", "t_sat_p1_s", "t_sat_n1_s",
          "t_sat_p2_s", "t_sat_n2_s", "t_sat_any_s", "t_aw1_s", "t_aw2_s")
TRANSIENTS = ("index", "direction", "axis", "ramp_s", "dF_N", "step", "step_mm", "overshoot_pct", "rise_time_s",
              "settling_time_s", "ss_error", "ss_error_mm", "imp_dev_mm", "imp_dev_pct", "K_app", "B_app", "M_app",
              "K_req", "B_req", "M_req", "startup", "signal", "unit", "t_step", "move_s", "from", "to",
              "end_stop", "stop_s")
OPAQUE = ("provenance",)      # described by their own module, not walked by unknown_keys


def units() -> dict:
    """The ``units`` entry of a ``summary.json``, nested as a controller's entry:
    ``{"tracking": {key: unit}, "stiffness": {key: unit}, "valve_maps": {key: unit} (of each map),
    "transients": {key: unit} (of its plateau and step entries), "limits": {key: unit}, key: unit}``."""
    return {"tracking": {k: SUMMARY[k][0] for k in TRACKING}, "stiffness": {k: SUMMARY[k][0] for k in STIFFNESS},
            "valve_maps": {k: SUMMARY[k][0] for k in VALVE_MAP},
            "transients": {k: SUMMARY[k][0] for k in TRANSIENTS}, "limits": {k: SUMMARY[k][0] for k in LIMITS},
            **{k: SUMMARY[k][0] for k in ENTRY}}


def unknown_keys(summary: dict) -> list[str]:
    """Dotted paths of the keys of ``summary`` that :data:`SUMMARY` does not document (empty: all known)."""
    out = []

    def walk(node, path, structural):
        if isinstance(node, dict):
            for k, v in node.items():
                here = f"{path}.{k}" if path else k
                if (k == "units" and not path) or k in OPAQUE:
                    continue
                if not (structural or k in controller_table.NAMES) and k not in SUMMARY:
                    out.append(here)
                walk(v, here, k == "scenarios")
        elif isinstance(node, list):
            for i, v in enumerate(node):
                walk(v, f"{path}[{i}]", False)

    walk(summary, "", False)
    return sorted(set(out))


def markdown() -> str:
    """The page ``docs/outputs.md``."""
    lines = ["# Outputs of `python -m birthsim.run`: the keys of `summary.json`", "",
             "Generated by `python -m birthsim.outputs` from `src/birthsim/outputs.py` (do not edit by hand).", "",
             "`summary.json` has one entry per controller (tracking from the first scenario without forces, "
             "stiffness from the first scenario with disturbance plateaus, times summed), `scenarios` "
             "(per scenario and controller, the same entries for that run), `provenance` and `units` (the "
             "units below, nested as a controller's entry).  The logs `<scenario>_<controller>.npz` carry "
             "their signals' units in their `meta` (`units`, see `src/birthsim/logio.py`).", "",
             "| key | unit | meaning |", "|---|---|---|"]
    lines += [f"| `{k}` | {u} | {doc} |" for k, (u, doc) in SUMMARY.items()]
    lines += ["", "`python -m birthsim.zwidth` (the rendered impedance in frequency, the Z-width maps, the chirp "
              "validation) writes its own folder, `runs/zwidth/` by default: its files and keys are in "
              "`docs/zwidth.md`."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.stdout.write(markdown())
