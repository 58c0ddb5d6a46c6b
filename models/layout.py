"""Named vector layouts: the one table that knows where each element of a boundary vector sits.

Every vector that crosses a boundary (symbolic model <-> generated C <-> Python runtime
<-> logs) is declared here once, as a :class:`Layout` of named elements with units.  The
generator writes their sizes and offsets into ``generated/birthsim_sizes.h`` and their
names into ``generated/manifest.json``; the runtime packs and reads them by name
(``STATE["P"]`` is the slice of the four chamber pressures, ``STATE.take(x, "y1")`` the
first piston position).  A positional slice of one of these vectors anywhere else is a
bug waiting for the next element.

Pure Python (no CasADi, no NumPy): the runtime imports it without the symbolic tools.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Element:
    """One entry of a vector: its name, unit and a one-line meaning."""

    name: str
    unit: str
    doc: str = ""


class Layout:
    """An ordered set of named elements, optionally grouped into contiguous runs.

    Parameters
    ----------
    name : str
        The vector's name (``state``, ``meas``, ...); the C macros are ``BIRTHSIM_<NAME>_*``.
    elements : sequence of Element
    groups : dict, optional
        ``group name -> element names``; each group must be a contiguous run in order.
    doc : str
        What the vector is, with the paper's equations.
    """

    def __init__(self, name: str, elements, groups: dict | None = None, doc: str = ""):
        self.name = name
        self.elements = tuple(elements)
        self.doc = doc
        self.names = tuple(e.name for e in self.elements)
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"layout {name!r}: duplicate element names")
        self._index = {n: i for i, n in enumerate(self.names)}
        self.groups: dict[str, slice] = {}
        for g, members in (groups or {}).items():
            idx = [self.index(m) for m in members]
            if idx != list(range(idx[0], idx[0] + len(idx))):
                raise ValueError(f"layout {name!r}: group {g!r} is not a contiguous run")
            if g in self._index:
                raise ValueError(f"layout {name!r}: group {g!r} shadows an element")
            self.groups[g] = slice(idx[0], idx[0] + len(idx))

    @property
    def size(self) -> int:
        return len(self.elements)

    def __len__(self) -> int:
        return len(self.elements)

    @property
    def units(self) -> tuple[str, ...]:
        return tuple(e.unit for e in self.elements)

    def index(self, name: str) -> int:
        """Position of element ``name``; an unknown name raises KeyError naming the known ones."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"layout {self.name!r} has no element {name!r}; elements: {', '.join(self.names)}") \
                from None

    def __getitem__(self, key):
        """An element's position (int), a group's slice, or a list of positions for a tuple of names."""
        if isinstance(key, tuple):
            return [self.index(k) for k in key]
        if key in self.groups:
            return self.groups[key]
        return self.index(key)

    def take(self, arr, key):
        """``arr[..., self[key]]``: read elements by name along the last axis."""
        return arr[..., self[key]]

    def unit(self, name: str) -> str:
        return self.elements[self.index(name)].unit

    def group_names(self, group: str) -> tuple[str, ...]:
        return self.names[self.groups[group]]

    def pack(self, values: dict):
        """A NumPy array ``(..., size)`` from ``{element name: value or array}``; every element once.

        Values broadcast against each other (scalars, or arrays of one common shape).
        """
        import numpy as np

        missing = [n for n in self.names if n not in values]
        unknown = [n for n in values if n not in self._index]
        if missing or unknown:
            raise KeyError(f"layout {self.name!r}: missing {missing}, unknown {unknown}")
        cols = np.broadcast_arrays(*(np.asarray(values[n], dtype=float) for n in self.names))
        return np.ascontiguousarray(np.stack(cols, axis=-1))

    def manifest(self) -> dict:
        """The layout as the manifest records it."""
        return {"doc": self.doc, "elements": [{"name": e.name, "unit": e.unit, "doc": e.doc} for e in self.elements],
                "groups": {g: [s.start, s.stop] for g, s in self.groups.items()}}

    def c_macros(self) -> list[str]:
        """``#define`` lines: the size, every element's offset and every group's offset and length."""
        tag = self.name.upper()
        out = [f"/* {self.name}: {self.doc} */" if self.doc else f"/* {self.name} */",
               f"#define BIRTHSIM_{tag}_N {self.size}"]
        out += [f"#define BIRTHSIM_{tag}_{c_name(e.name)} {i}  /* {_c_comment(e)} */"
                for i, e in enumerate(self.elements)]
        for g, s in self.groups.items():
            out += [f"#define BIRTHSIM_{tag}_G_{c_name(g)} {s.start}",
                    f"#define BIRTHSIM_{tag}_G_{c_name(g)}_N {s.stop - s.start}"]
        return out


def _c_comment(e: Element) -> str:
    """``unit, doc`` of an element for a C comment (no comment terminator inside)."""
    text = f"{e.unit}, {e.doc}" if e.doc else e.unit
    return text.replace("*/", "* /")


def c_name(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name).upper()


def concat(name: str, blocks: dict, doc: str = "") -> Layout:
    """A layout made of whole layouts one after the other; each block is a group."""
    elements, groups = [], {}
    for g, lay in blocks.items():
        elements += lay.elements
        groups[g] = lay.names
    return Layout(name, elements, groups, doc)


def _E(spec: str) -> list[Element]:
    """Elements from ``"name unit; name unit; ..."`` (units without spaces)."""
    out = []
    for item in spec.split(";"):
        name, unit = item.split()
        out.append(Element(name, unit))
    return out


# --- the plant (models/plant.py) ----------------------------------------------------
STATE = Layout(
    "state",
    [Element("y1", "m", "piston position, cylinder 1 (eq. 10)"), Element("y2", "m", "piston position, cylinder 2"),
     Element("v1", "m/s", "piston velocity, cylinder 1"), Element("v2", "m/s", "piston velocity, cylinder 2"),
     *[Element(f"P_{c}", "Pa", f"absolute pressure, chamber {c.upper()} (eq. 11)") for c in ("p1", "n1", "p2", "n2")],
     *[Element(f"T_{c}", "K", f"air temperature, chamber {c.upper()} (eq. 11)") for c in ("p1", "n1", "p2", "n2")],
     *[Element(f"zb{i}", "m", f"LuGre bristle deflection, cylinder {i} (friction_lugre = 1; stays 0 under eq. 9)")
       for i in (1, 2)]],
    {"q": ("y1", "y2"), "qdot": ("v1", "v2"), "P": ("P_p1", "P_n1", "P_p2", "P_n2"),
     "T": ("T_p1", "T_n1", "T_p2", "T_n2"), "zb": ("zb1", "zb2")},
    "plant state (section 3), SI, pressures absolute; zb: the LuGre friction's bristles (models/dynamics.py)")

VOLTAGES = Layout("voltages", _E("U_p1 V; U_n1 V; U_p2 V; U_n2 V"),
                  doc="servovalve set-points, one valve per chamber, 5 V closed (section 3.4)")
FORCE = Layout("force", [Element("F_ex", "N", "external force along x at O2"),
                         Element("F_ey", "N", "external force along y at O2")],
               doc="end-effector force (eq. 66)")
FLOWS = Layout("flows", _E("q_p1 kg/s; q_n1 kg/s; q_p2 kg/s; q_n2 kg/s"),
               doc="chamber mass flows, positive entering (eq. 11)")

# --- what the controllers see and are given (models/controllers.py) -----------------
MEAS = Layout(
    "meas", STATE.elements[:8], {"q": ("y1", "y2"), "qdot": ("v1", "v2"), "P": ("P_p1", "P_n1", "P_p2", "P_n2")},
    "what a rig measures or estimates: positions, velocities, four pressures")
REF = Layout(
    "ref",
    _E("y_d1 m; v_d1 m/s; a_d1 m/s^2; j_d1 m/s^3; y_d2 m; v_d2 m/s; a_d2 m/s^2; j_d2 m/s^3; "
       "K_pneud1 N/m; dK_pneud1 N/(m*s); K_pneud2 N/m; dK_pneud2 N/(m*s)"),
    {"cyl1": ("y_d1", "v_d1", "a_d1", "j_d1"), "cyl2": ("y_d2", "v_d2", "a_d2", "j_d2"),
     "kpneu1": ("K_pneud1", "dK_pneud1"), "kpneu2": ("K_pneud2", "dK_pneud2")},
    "joint references with their derivatives (eq. 22) and pneumatic stiffness references (section 5)")
SCHED = Layout("sched", _E("K_clx N/m; K_cly N/m; B_cl1 N*s/m; B_cl2 N*s/m; K_clxy N/m"),
               {"K_cart": ("K_clx", "K_cly"), "B_cl": ("B_cl1", "B_cl2")},
               "closed-loop stiffness (Cartesian, eq. 67: the diagonal K_clx, K_cly and the off-diagonal K_clxy, "
               "which only a controller with a full Cartesian stiffness renders) and joint damping (eq. 62)")
XI = Layout("xi", [Element("xi1", "N*s", "int z3 dt (31); full-model controller: int z_F2 dt"),
                   Element("xi2", "N*s", "int z7 dt (47); full-model controller: int z_F1 dt"),
                   Element("obs_x", "N*s", "external-force observer state s, x (models/observer.py)"),
                   Element("obs_y", "N*s", "external-force observer state s, y")],
            {"force": ("xi1", "xi2"), "obs": ("obs_x", "obs_y")},
            "controller states integrated by the caller (xi += T xi_dot): the force loops' integrators "
            "int z3 dt (31), int z7 dt (47), and the external-force observer's momentum integral")
F_HAT = Layout("f_hat", [Element("F_hat_x", "N", "observed external force along x at O2 (models/observer.py)"),
                         Element("F_hat_y", "N", "observed external force along y at O2")],
               doc="the external-force observer's estimate of (F_ex, F_ey) (eq. 66), from the model, no force sensor")
Z = Layout("z", _E("z1 m; z2 m/s; z3 N; z4 N/m; z5 m; z6 m/s; z7 N; z8 N/m"),
           doc="tracking errors: backstepping eqs. 23-50; impedance the same kinds (position, velocity, force, "
               "stiffness errors)")
U_AT = Layout("u_AT", _E("q_mA2 kg/s; q_mT2 kg/s; q_mA1 kg/s; q_mT1 kg/s"),
              doc="virtual flows of the A-T transform (eqs. 14, 20)")
QREQ = Layout("q_req", _E("qreq_p1 kg/s; qreq_n1 kg/s; qreq_p2 kg/s; qreq_n2 kg/s"),
              doc="chamber flows requested by the controller (inverse of eq. 14)")
QSAT = Layout("q_sat", _E("qsat_p1 kg/s; qsat_n1 kg/s; qsat_p2 kg/s; qsat_n2 kg/s"),
              doc="chamber flows the valves can deliver (inverse map, saturated)")
AW = Layout("aw", [Element("aw1", "-", "cylinder 1's force integrator xi2: 0 integrating; held: 1 valve saturation, "
                                       "2 end stop, 3 both (models/antiwindup.py)"),
                   Element("aw2", "-", "cylinder 2's force integrator xi1: likewise")],
            doc="anti-windup flags per cylinder: why its force integrator was held this period (conditional "
                "integration, models/antiwindup.py)")
GAINS = Layout("gains", _E("C1 1/s; C2 1/s; C5 1/s; C6 1/s; K_cl1 N/m; K_cl2 N/m"),
               {"C": ("C1", "C2", "C5", "C6"), "K_cl": ("K_cl1", "K_cl2")},
               "gains of eq. (63) and joint stiffnesses of eq. (67) in use")



def ref_from_jets(q_d, v_d, a_d, j_d, K_pneud, dK_pneud):
    """The ``ref`` vector(s) from joint jets and stiffness references.

    Each argument is ``(..., 2)`` in joint order (cylinder 1, cylinder 2): the outputs of
    the generated ``joint_reference`` (eqs. 4, 22) and the K_pneud references with their
    rates.  Returns ``(..., REF.size)``.
    """
    jets = {"y_d": q_d, "v_d": v_d, "a_d": a_d, "j_d": j_d, "K_pneud": K_pneud, "dK_pneud": dK_pneud}
    return REF.pack({f"{k}{i + 1}": v[..., i] for k, v in jets.items() for i in range(2)})


# --- the control model (models/control_model.py, eqs. 19, 20) ------------------------
CM_STATE = Layout("cm_state", _E("y2 m; v2 m/s; F_pneu2 N; K_pneu2 N/m; y1 m; v1 m/s; F_pneu1 N; K_pneu1 N/m"),
                  {"cyl2": ("y2", "v2", "F_pneu2", "K_pneu2"), "cyl1": ("y1", "v1", "F_pneu1", "K_pneu1")},
                  "state X of the strict-feedback control model (eq. 20)")
CM_INPUT = Layout("cm_input", U_AT.elements, doc="input U of the control model (eq. 20)")
CMF_STATE = Layout("cmf_state", _E("y1 m; y2 m; v1 m/s; v2 m/s; F_pneu1 N; F_pneu2 N; K_pneu1 N/m; K_pneu2 N/m"),
                   {"q": ("y1", "y2"), "qdot": ("v1", "v2"), "F": ("F_pneu1", "F_pneu2"),
                    "K": ("K_pneu1", "K_pneu2")},
                   "state of the full control model (models/control_model_full.py), joint order")

# --- the simulation log of the C driver (one row per control period) ----------------
# Its blocks are named as the controller outputs they hold (codegen/registry.py CONTROLLER_OUTPUTS).
MEAS_USED = Layout("meas_used", [Element(f"m_{e.name}", e.unit, f"{e.doc} as the controller saw it")
                                 for e in MEAS.elements],
                   {"q": ("m_y1", "m_y2"), "qdot": ("m_v1", "m_v2"), "P": ("m_P_p1", "m_P_n1", "m_P_p2", "m_P_n2")},
                   "the controller's input meas (exact state, or the estimate under rig sensing)")
LOG = concat("log", {"x": STATE, "U": VOLTAGES, "xi": XI, "z": Z, "u_AT": U_AT, "q_req": QREQ, "q_sat": QSAT,
                     "gains": GAINS, "meas": MEAS_USED, "F_hat": F_HAT, "aw": AW},
             "one row per control period: plant state at its start, the controller's outputs, its integrators, "
             "the measurement it used, the external force it observed, its integrators' anti-windup flags")

# --- the sensing configuration (codegen/c/birthsim_sense.h; packed by src/birthsim/sensing.py) ---
SENSE = Layout(
    "sense",
    [Element("spool", "-", "1: valve spool lag tau_valve of the plant's parameters; 0: none"),
     Element("u_closed", "V", "set-point of the closed mid position (spool state at start)"),
     Element("p_span", "Pa", "pressure sensor span"), Element("p_v_zero", "V", "sensor output at 0 gauge"),
     Element("p_v_span", "V", "sensor output over the span"),
     Element("p_accuracy", "-", "null offset bound, fraction of v_span"),
     Element("p_span_err", "-", "span error bound, fraction of the span"),
     Element("p_nonlin", "-", "nonlinearity bound (BFSL), fraction of the span"),
     Element("p_hyst", "-", "hysteresis half-width bound, fraction of the span"),
     Element("p_hyst_w", "-", "pressure change over which the hysteresis state turns, fraction of the span"),
     Element("p_noise", "V", "sensor white noise, RMS"),
     Element("p_sat_lo", "V", "lowest output"), Element("p_sat_hi", "V", "highest output"),
     Element("p_lsb", "V", "ADC quantization step (0: none)"),
     Element("tr_period", "s", "tracker sampling period"),
     Element("tr_noise", "m", "tracker white noise per sample and axis, RMS (its resolution)"),
     Element("tr_latency", "s", "tracker latency"),
     Element("tr_acc_rms", "m", "tracker static-accuracy field, RMS per axis over the box"),
     Element("tr_acc_len", "m", "correlation length of the static-accuracy field"),
     Element("tr_acc_terms", "-", "cosine terms of the field per axis"),
     Element("tr_box_x_lo", "m", "box of the field's RMS: lowest x_c"), Element("tr_box_x_hi", "m", "highest x_c"),
     Element("tr_box_y_lo", "m", "lowest y_c"), Element("tr_box_y_hi", "m", "highest y_c"),
     Element("est_kind", "-", "estimator: 0 alpha-beta, 1 Kalman (models/estimation.py)"),
     Element("est_bandwidth", "Hz", "alpha-beta: double pole"), Element("est_v_max", "m/s", "velocity clamp"),
     Element("est_dt_min", "s", "alpha-beta: shortest sample interval used in the gains"),
     Element("est_dt_max", "s", "a longer gap restarts the estimator"),
     Element("est_sigma_pos", "m", "Kalman: tracker white noise per sample and axis, RMS"),
     Element("est_q_acc", "m/s^1.5", "Kalman: white acceleration noise on the velocity, per sqrt(s)"),
     Element("est_q_dist", "m/s^2.5", "Kalman: white rate noise of the disturbance d, per sqrt(s)"),
     Element("est_init_v", "m/s", "Kalman: initial velocity standard deviation"),
     Element("est_init_d", "m/s^2", "Kalman: initial disturbance standard deviation"),
     Element("est_v_sgn", "m/s", "Kalman: Coulomb sign smoothing of the prediction (models/estimation.py)")],
    {"pressure": ("p_span", "p_v_zero", "p_v_span", "p_accuracy", "p_span_err", "p_nonlin", "p_hyst", "p_hyst_w",
                  "p_noise", "p_sat_lo", "p_sat_hi", "p_lsb"),
     "tracker": ("tr_period", "tr_noise", "tr_latency", "tr_acc_rms", "tr_acc_len", "tr_acc_terms", "tr_box_x_lo",
                 "tr_box_x_hi", "tr_box_y_lo", "tr_box_y_hi"),
     "estimator": ("est_kind", "est_bandwidth", "est_v_max", "est_dt_min", "est_dt_max", "est_sigma_pos",
                   "est_q_acc", "est_q_dist", "est_init_v", "est_init_d", "est_v_sgn")},
    "the rig's sensor chain and the loop's estimator (docs/NOTES.md section 3)")

# --- margins (positive inside the feasible set): name -> (doc, ((element, unit, meaning), ...)) ---
_MARGINS = {
    "workspace_margins": ("workspace margins of kinematics.workspace_margins", (
        ("stroke_y1", "m", "stroke y1 (|y1| <= l1/2)"), ("stroke_y2", "m", "stroke y2 (|y2| <= l2/2)"),
        ("asin_theta1", "-", "arcsin domain of theta1 (eq. 2)"),
        ("asin_theta3", "-", "arcsin domain of theta3 (eq. 2)"),
        ("asin_theta5", "-", "arcsin domain of theta5 (eq. 2)"))),
    "tuning_margins": ("eq. (64) margins of tuning.gains, >= 0 when feasible", (
        ("K_cl1", "N/m", "K_cl1 > M r2^2/(d6^2 cos th5)  (eq. 64, first)"),
        ("K_cl2", "N/m", "K_cl2 > M  (eq. 64, second)"),
        ("B_cl1", "N*s/m", "B_cl1 >= 2 sqrt(m1 (K_cl1 - m1))  (eq. 64, third)"),
        ("B_cl2", "N*s/m", "B_cl2 >= 2 sqrt(M (K_cl2 - M))  (eq. 64, fourth)"))),
    "full_tuning_margins": ("feasibility margins of the full-model controller's tuning "
                            "(tuning.cartesian_feasibility), >= 0 when feasible", (
        ("K_min", "N/m", "lambda_min(K_cart) >= M  (K_cart positive definite, the floor of eq. 64 on K_cl2)"),
        ("B_min", "N*s/m", "lambda_min(B_cart) >= M  (B_cart = J^-T diag(B_cl1, B_cl2) J^-1 positive definite)"),
        ("bandwidth", "1/s",
         "sqrt(lambda_max(K_cart)/M) <= min(C3, C7) / ctl_full_bw_ratio  (force loop faster than the mechanics)"))),
}
WORKSPACE_MARGINS, TUNING_MARGINS, FULL_TUNING_MARGINS = (
    Layout(name, [Element(*e) for e in elements], doc=doc) for name, (doc, elements) in _MARGINS.items())

WORKSPACE_MARGIN_NAMES = tuple(e.doc for e in WORKSPACE_MARGINS.elements)
TUNING_MARGIN_NAMES = tuple(e.doc for e in TUNING_MARGINS.elements)

# --- one control tick of the hardware loop (codegen/c/birthsim_tick.h; src/birthsim/rt/control_loop.py) ---
# Fault kinds of the loop's watchdog, in bit order (bit i = 1 << i): rt/safety.py documents each.
FAULT_KINDS = ("timeout", "packet", "delayed", "tracker_stale", "nan", "sensor_range", "pressure", "stroke",
               "workspace", "rig", "controller", "internal", "operator")
# Loop states (logged as numbers): WAIT -> RUN <-> SAFE -> STOP.
LOOP_STATES = ("wait", "run", "safe", "stop")

TICK_CFG = Layout(
    "tick_cfg",
    [Element("period", "s", "control period T"),
     Element("controller", "-", "controller C id (birthsim_controllers.h)"),
     Element("u_min", "V", "lowest set-point sent"), Element("u_max", "V", "highest set-point sent"),
     Element("u_safe", "V", "the safe state: closed mid position"),
     Element("sensor_timeout", "s", "without a valid sensor sample -> timeout fault"),
     Element("packet_age_max", "s", "bound on a sample's age from the echoed command -> delayed fault"),
     Element("tracker_timeout", "s", "oldest acceptable tracker sample -> tracker_stale fault"),
     Element("packet_fault_hold", "s", "a malformed datagram keeps the packet fault this long"),
     Element("arm_after", "s", "of healthy data before arming"),
     Element("arm_samples", "-", "sensor datagrams received in a row with no fault before arming (and auto-recover)"),
     Element("auto_recover", "s", "of healthy data after a fault to re-arm; 0: latch"),
     Element("stroke_margin", "m", "kept from each stroke end by the estimate"),
     Element("stop_hysteresis", "m", "an end-stop contact ends this much beyond ctl_aw_stop_margin"),
     Element("p_min", "Pa", "absolute pressure floor"), Element("p_max", "Pa", "absolute pressure ceiling"),
     Element("v_valid_lo", "V", "pressure output below: sensor fault"),
     Element("v_valid_hi", "V", "pressure output above: sensor fault"),
     Element("p_span", "Pa", "pressure line: span"), Element("p_v_zero", "V", "pressure line: output at 0 gauge"),
     Element("p_v_span", "V", "pressure line: output over the span"),
     Element("tare_samples", "-", "samples before the first arming averaged into the sensor offsets (0: none)"),
     Element("rig_fault_mask", "bits", "rig flags that are a rig fault (protocol RIG_FAULT_MASK)"),
     Element("ref_speed", "m/s", "mean speed of a reference move"),
     Element("ref_min_time", "s", "shortest reference move"),
     Element("ref_duration_max", "s", "longest reference move (REF_DURATION_MAX)"),
     Element("k_pneud_max", "N/m", "bound of a K_pneud reference (K_PNEUD_MAX)"),
     Element("path_points", "-", "points checked along a straight move (PATH_POINTS)"),
     Element("x_cd", "m", "initial target x"), Element("y_cd", "m", "initial target y"),
     Element("K_pneud1", "N/m", "initial K_pneud reference, cylinder 1"),
     Element("K_pneud2", "N/m", "initial K_pneud reference, cylinder 2"),
     *[Element(e.name, e.unit, f"initial schedule: {e.name}") for e in SCHED.elements],
     Element("k_pneud_min", "N/m", "floor of the K_pneud an arming move starts from (K_PNEUD_ARM_MIN)")],
    {"sched": SCHED.names},
    "the loop's settings as one tick reads them (rt/config.py LoopConfig; packed by rt/control_loop.py)")

TICK_IN = Layout(
    "tick_in",
    [Element("k", "-", "tick index"), Element("t", "s", "loop time k T"),
     Element("now", "s", "loop clock at the tick's start"),
     Element("n_pkt_err", "-", "malformed datagrams rejected since the last tick (packet faults)"),
     Element("new_sample", "-", "1: the fields below hold a new valid sensor sample; 0: none arrived"),
     Element("t_rx", "s", "loop clock at its receipt"), Element("seq", "-", "the rig's datagram counter"),
     Element("t_rig", "s", "the rig's clock at sending"),
     *[Element(f"V_{c}", "V", f"pressure sensor output, chamber {c.upper()}") for c in ("p1", "n1", "p2", "n2")],
     Element("x_m", "m", "tracker pose x_c of the latest tracker sample"), Element("y_m", "m", "tracker pose y_c"),
     Element("tracker_age", "s", "age of the pose at t_rig"), Element("tracker_seq", "-", "tracker sample counter"),
     Element("age_bound", "s", "upper bound of the sample's age at t_rx (NaN: unknown)"),
     Element("rig_flags", "bits", "the rig's RIG_* flags")],
    {"volts": ("V_p1", "V_n1", "V_p2", "V_n2"), "pose": ("x_m", "y_m")},
    "one tick's input: its time and, if one arrived, the newest valid sensor sample")

# command kinds of tick_cmd.kind (the shell parses and authenticates the request)
TICK_COMMANDS = ("none", "set", "ref", "reset", "safe")
_CMD_VALUES = [*[Element(e.name, e.unit, f"set: {e.name}") for e in SCHED.elements],
               Element("x", "m", "ref: target x_cd"), Element("y", "m", "ref: target y_cd"),
               Element("K_pneud1", "N/m", "ref: target K_pneud1"), Element("K_pneud2", "N/m", "ref: target K_pneud2"),
               Element("duration", "s", "ref: shortest move wanted")]
TICK_CMD = Layout(
    "tick_cmd",
    [Element("kind", "-", "command: index in TICK_COMMANDS (0: none this tick)"),
     Element("given", "bits", "bit i set: value element i (counted from K_clx) was given"), *_CMD_VALUES],
    {"values": tuple(e.name for e in _CMD_VALUES), "sched": SCHED.names},
    "at most one decoded command per tick")

# result codes of a command (tick_out.cmd_result); the shell formats the reply from them
TICK_RESULTS = ("ok", "check", "moving", "not_finite", "k_range", "duration", "too_long", "reset_stopping",
                "reset_active", "reset_running", "reset_done", "safe_latched", "bad_kind")
# codes of a path check (tick_check.code): the reasons of workspace.py and feasibility.py, in their order
TICK_CHECKS = ("ok", "pos_not_finite", "no_ikm", "workspace", "sched_not_finite", "k_clxy", "negative", "eq64",
               "margins")
TICK_CHECK = Layout(
    "tick_check",
    [Element("code", "-", "index in TICK_CHECKS"), Element("x", "m", "the point refused: x_c"),
     Element("y", "m", "the point refused: y_c"), Element("q1", "m", "its y1 (IKM)"), Element("q2", "m", "its y2"),
     Element("index", "-", "workspace: margin index; negative: schedule element index"),
     Element("value", "-", "the value refused (unit of the element named)"),
     *[Element(f"m{i + 1}", "-", f"margin {i + 1} of the check (workspace, tuning or the controller's)")
       for i in range(5)],
     Element("K_cl1", "N/m", "eq. (67) joint stiffness at the point"), Element("K_cl2", "N/m", "likewise")],
    {"margins": tuple(f"m{i + 1}" for i in range(5))},
    "why a reference path or a schedule was refused (workspace.py check_cartesian, feasibility.py check)")

# state-transition reasons (tick_event.why)
TICK_WHY = ("none", "data_healthy", "auto_recover", "fault", "reset", "stop")
TICK_EVENT_TYPES = ("none", "fault", "state", "tare", "arm", "end_stop")
TICK_EVENT = Layout(
    "tick_event",
    [Element("type", "-", "index in TICK_EVENT_TYPES"),
     Element("a", "-", "fault: kind bit index; state: old state; end_stop: the cylinder (1, 2)"),
     Element("b", "-", "fault: state before; state: new state; end_stop: the stop, +1 at y = +l/2, -1 at y = -l/2"),
     Element("why", "-", "state: index in TICK_WHY; fault: 1 if raised by the arming move; end_stop: 1 contact "
             "begins, 0 it ends"),
     Element("value", "-", "state: healthy time (s) of an auto-recover, healthy datagrams in a row of an arming, "
             "the last fault kind of a fault; end_stop: the estimated position y_i (m)")],
    doc="one event of a tick, in the order it happened (the shell logs them)")
# events a tick can report: 13 fault kinds, the arming's fault, 4 transitions, tare, arm, 4 spare, and 4 end-stop
# contacts (an end and a begin per cylinder)
TICK_EVENTS_MAX = 28
TICK_PATH_MAX = 101      # most points a path check may take (tick_cfg.path_points)

_FAULT_FIELDS = (("variant", "-", "which message of the kind"), ("index", "-", "element (chamber, cylinder)"),
                 ("value", "-", "the value seen (unit of the kind)"), ("bound", "-", "the bound it violated"))
TICK_OUT = Layout(
    "tick_out",
    [Element("state", "-", "state acted on (index in LOOP_STATES)"),
     Element("state_before", "-", "state at the tick's start"),
     Element("active", "bits", "fault bits of this tick (FAULT_KINDS order)"),
     Element("rising", "bits", "bits that rose this tick (a new episode each)"),
     Element("latched", "bits", "kinds latched until a reset"),
     Element("run", "-", "1: U holds the controller's clamped voltages; 0: the safe state"),
     Element("ctl_called", "-", "1: the controller was called (z, gains, xi_dot valid)"),
     Element("pkt_new_cause", "-", "1: the first malformed datagram of this tick starts a packet episode"),
     Element("n_events", "-", "events written"),
     Element("cmd_state", "-", "state when the command was applied"),
     Element("cmd_result", "-", "index in TICK_RESULTS"), Element("cmd_index", "-", "element named by the result"),
     Element("cmd_value", "-", "the value refused"), Element("cmd_bound", "-", "the bound it violated"),
     Element("cmd_duration", "s", "ref: duration of the move started"),
     *[Element(f"cmd_chk_{e.name}", e.unit, f"command check: {e.doc}") for e in TICK_CHECK.elements],
     *[Element(f"arm_chk_{e.name}", e.unit, f"arming check: {e.doc}") for e in TICK_CHECK.elements],
     *[Element(f"f_{k}_{n}", u, f"{k}: {d}") for k in FAULT_KINDS for n, u, d in _FAULT_FIELDS],
     *[Element(f"U_{c}", "V", f"set-point written, chamber {c.upper()}") for c in ("p1", "n1", "p2", "n2")],
     *[Element(f"P_{c}", "Pa", f"pressure the estimator used (tared), chamber {c.upper()}")
       for c in ("p1", "n1", "p2", "n2")],
     *[Element(f"p_offset_{c}", "Pa", f"tare offset, chamber {c.upper()}") for c in ("p1", "n1", "p2", "n2")],
     Element("tare_n", "-", "samples averaged into the tare"),
     *[Element(f"est_{e.name}", e.unit, f"estimate: {e.doc}") for e in MEAS.elements],
     Element("y1_m", "m", "IKM of the latest tracker sample, cylinder 1"), Element("y2_m", "m", "likewise, 2"),
     Element("F_pneu1", "N", "pneumatic force from the pressures (eq. 8)"), Element("F_pneu2", "N", "likewise"),
     Element("K_pneu1", "N/m", "pneumatic stiffness the controller tracks (eq. 15)"),
     Element("K_pneu2", "N/m", "likewise"),
     Element("x_cd", "m", "reference position x of the last reference computed"), Element("y_cd", "m", "likewise y"),
     *[Element(f"ref_{e.name}", e.unit, f"reference: {e.doc}") for e in REF.elements],
     *[Element(f"sched_{e.name}", e.unit, f"schedule: {e.doc}") for e in SCHED.elements],
     *[Element(e.name, e.unit, e.doc) for e in XI.elements],
     *[Element(f"{e.name}_dot", "N", f"rate of {e.name}") for e in XI.elements],
     *[Element(e.name, e.unit, e.doc) for e in Z.elements], *[Element(e.name, e.unit, e.doc) for e in GAINS.elements],
     *[Element(e.name, e.unit, e.doc) for e in F_HAT.elements],
     Element("target_x", "m", "target x_cd"), Element("target_y", "m", "target y_cd"),
     Element("target_K1", "N/m", "target K_pneud1"), Element("target_K2", "N/m", "target K_pneud2"),
     Element("moving", "-", "1: a reference move is in progress"),
     Element("move_t0", "s", "start of the current move"), Element("move_T", "s", "its duration (0: none)"),
     Element("arm_x", "m", "arming: start x"), Element("arm_y", "m", "arming: start y"),
     Element("arm_K1", "N/m", "arming: start K_pneud1"), Element("arm_K2", "N/m", "arming: start K_pneud2"),
     Element("arm_duration", "s", "arming: move duration"),
     *[Element(e.name, e.unit, e.doc) for e in AW.elements],
     Element("stop1", "-", "end-stop contact of cylinder 1 by the estimate: +1 within ctl_aw_stop_margin of +l1/2, "
             "-1 of -l1/2, 0 none (an end_stop event at each change)"),
     Element("stop2", "-", "likewise, cylinder 2")],
    {"cmd_chk": tuple(f"cmd_chk_{n}" for n in TICK_CHECK.names),
     "arm_chk": tuple(f"arm_chk_{n}" for n in TICK_CHECK.names),
     "faults": tuple(f"f_{k}_{n}" for k in FAULT_KINDS for n, _, _ in _FAULT_FIELDS),
     "U": ("U_p1", "U_n1", "U_p2", "U_n2"), "P": ("P_p1", "P_n1", "P_p2", "P_n2"),
     "p_offset": ("p_offset_p1", "p_offset_n1", "p_offset_p2", "p_offset_n2"),
     "meas": tuple(f"est_{n}" for n in MEAS.names), "y_m": ("y1_m", "y2_m"),
     "F_pneu": ("F_pneu1", "F_pneu2"), "K_pneu": ("K_pneu1", "K_pneu2"), "pos_d": ("x_cd", "y_cd"),
     "ref": tuple(f"ref_{n}" for n in REF.names), "sched": tuple(f"sched_{n}" for n in SCHED.names),
     "xi": XI.names, "xi_dot": tuple(f"{n}_dot" for n in XI.names), "z": Z.names, "gains": GAINS.names,
     "F_hat": F_HAT.names, "aw": AW.names, "stop": ("stop1", "stop2"),
     "target": ("target_x", "target_y", "target_K1", "target_K2"),
     "arm": ("arm_x", "arm_y", "arm_K1", "arm_K2", "arm_duration")},
    "one tick's outputs: state, faults with the numbers of their messages, the command's result, the "
    "set-points, the estimate, the reference and the controller's internals")

# Every layout that crosses the C boundary, for the manifest and the header.
ALL: tuple[Layout, ...] = (STATE, VOLTAGES, FORCE, FLOWS, MEAS, REF, SCHED, XI, Z, U_AT, QREQ, QSAT, GAINS, F_HAT, AW,
                           CM_STATE, CM_INPUT, CMF_STATE, MEAS_USED, LOG, SENSE, WORKSPACE_MARGINS, TUNING_MARGINS,
                           FULL_TUNING_MARGINS, TICK_CFG, TICK_IN, TICK_CMD, TICK_CHECK, TICK_EVENT, TICK_OUT)

# Divergence guard of the simulators: |y_i| beyond this many strokes stops a run.
STROKE_FACTOR = 2.0

# What the plant model covers (issue: a run that leaves it stops with status "out of the model",
# naming the time, the state and the bound).  [own], each with its reason:
# - chamber pressures inside the valve map's pressure grid (the plant's map is read there;
#   beyond, it would reuse its edge rows), to MODEL_P_TOL relative: round-off at the edges;
MODEL_P_TOL = 1e-3
# - air temperatures where the chamber model's constant heat capacities hold: air's c_p
#   varies by under 1.5 % from 200 K to 450 K (standard air tables), gamma = 1.4 of paper T3;
MODEL_T_RANGE = (200.0, 450.0)    # K
# - piston speeds within four times what the valves can feed: 100 l/min (ANR, NOTES 2) at
#   7 bar abs into the 4.91e-4 m^2 piston (paper T3) is 0.49 m/s.
MODEL_V_MAX = 2.0                 # m/s

# The imex step's friction cap (-): the largest h lambda of the friction mode at rest (lambda = the largest
# eigenvalue of M(q)^-1 diag(F_ci / v_sgn + F_vi)) at which the step is accepted.  Checked along the reference
# before a run (birthsim.sim.check_integrator) and at the plant's own pose after every control period of the run
# (birthsim_sim.c friction_too_fast: the run stops with status BIRTHSIM_STIFF_FRICTION, what was logged kept): a
# push can carry the pose to a smaller M11 than the reference's.  Measured (the disturbance run moved to y2,
# three starts, against RK4 at 10 us; docs/integrators.md): within the bounds at 13.8 (y2 = 0, 1 ms: 0.0062 mm at
# most), off by 0.013-0.021 mm at 14.9 (y2 = -0.01 m, 1 ms), by 0.8 % at 51 (y2 = -0.12 m, 1 ms); the paper's
# scenarios are at 7 to 9.3.  The cap lies between the last point within the bounds and the first outside.  The
# step's stiff Jacobian (models/plant.py stiff_jacobian) sets it: with the exact one the runs stay within the
# bounds up to 22 at 1 ms, and the 60 s disturbance run takes 0.076 s instead of 0.052 s.
IMEX_FRICTION_H_LAMBDA_MAX = 14.0
