"""The control tick in C (``generated/birthsim_tick.c``, API in ``birthsim_tick.h``), for the Python loop.

:class:`CTick` owns the tick's C state and its vectors (layouts ``tick_cfg``, ``tick_in``,
``tick_cmd``, ``tick_out``, ``tick_event`` of :mod:`birthsim_models.layout`), allocated
once; :meth:`CTick.tick` is one foreign call.  What the tick returns are numbers: the
messages of faults and refusals are formatted here (:func:`check_message`) and in
:mod:`birthsim.rt.safety` from them.
"""
from __future__ import annotations

import ctypes

import numpy as np

from birthsim_models import controller_table
from birthsim_models import layout as L

from .. import sensing
from ..feasibility import eq64_violations, margin_violations, outside_bounds
from .config import K_PNEUD_ARM_MIN, PATH_POINTS, REF_DURATION_MAX, K_PNEUD_MAX, LoopConfig
from . import protocol

_D = ctypes.POINTER(ctypes.c_double)
_V = ctypes.c_void_p

COMMANDS = {n: i for i, n in enumerate(L.TICK_COMMANDS)}
RESULTS = L.TICK_RESULTS
CHECKS = L.TICK_CHECKS
WHY = L.TICK_WHY
EVENT_TYPES = L.TICK_EVENT_TYPES


class _Cfg(ctypes.Structure):
    _fields_ = [("loop", _D), ("sense", _D), ("p", _D), ("valve_map", _D)]


def pack_cfg(cfg: LoopConfig, lib) -> np.ndarray:
    """The ``tick_cfg`` vector of a loop configuration."""
    ps = cfg.pressure
    v = {"period": cfg.period, "controller": float(controller_table.NAMES.index(cfg.controller)),
         "u_min": cfg.u_min, "u_max": cfg.u_max, "u_safe": cfg.u_safe, "sensor_timeout": cfg.sensor_timeout,
         "packet_age_max": cfg.packet_age_max, "tracker_timeout": cfg.tracker_timeout,
         "packet_fault_hold": cfg.packet_fault_hold, "arm_after": cfg.arm_after,
         "arm_samples": float(cfg.arm_samples), "auto_recover": cfg.auto_recover,
         "stroke_margin": cfg.stroke_margin, "stop_hysteresis": cfg.stop_hysteresis,
         "p_min": cfg.p_min, "p_max": cfg.p_max,
         "v_valid_lo": ps.v_valid_lo, "v_valid_hi": ps.v_valid_hi, "p_span": ps.span_pa, "p_v_zero": ps.v_zero,
         "p_v_span": ps.v_span, "tare_samples": float(cfg.tare_samples),
         "rig_fault_mask": float(protocol.RIG_FAULT_MASK), "ref_speed": cfg.ref_speed,
         "ref_min_time": cfg.ref_min_time, "ref_duration_max": REF_DURATION_MAX, "k_pneud_max": K_PNEUD_MAX,
         "path_points": float(PATH_POINTS), "x_cd": cfg.x_cd, "y_cd": cfg.y_cd, "K_pneud1": cfg.K_pneud1,
         "K_pneud2": cfg.K_pneud2, "k_pneud_min": K_PNEUD_ARM_MIN,
         **{n: getattr(cfg, n) for n in L.SCHED.names}}
    return L.TICK_CFG.pack(v)


def pack_command(c: np.ndarray, kind: str, values: dict) -> np.ndarray:
    """A decoded command into the tick's ``tick_cmd`` vector ``c`` (overwritten, returned): its kind,
    its values by element name and the ``given`` bit of each value present."""
    c[:] = 0.0
    c[L.TICK_CMD["kind"]] = L.TICK_COMMANDS.index(kind)
    given = 0
    for name, v in values.items():
        c[L.TICK_CMD[name]] = v
        given |= 1 << (L.TICK_CMD.names.index(name) - L.TICK_CMD["values"].start)
    c[L.TICK_CMD["given"]] = given
    return c


class CTick:
    """One loop's C tick state with its buffers; :meth:`tick` is one foreign call.

    Parameters
    ----------
    lib : Library
        The compiled library (``birthsim.load()``).
    cfg : LoopConfig
        The loop's settings.
    p : ndarray
        Controller parameters.
    valve_map : ValveMap, optional
        The map the controller inverts (:mod:`birthsim.valve_maps`; None: the synthesized map).
    """

    def __init__(self, lib, cfg: LoopConfig, p, valve_map=None):
        drv = lib.driver
        if drv is None:
            raise RuntimeError("the control tick needs the compiled library (birthsim.load()), not the CasADi path")
        c = self._c = drv.cdll
        for name, argtypes, restype in (
                ("birthsim_tick_state_size", [], ctypes.c_long),
                ("birthsim_tick_init", [_V, _V], ctypes.c_int),
                ("birthsim_tick", [_V, _V, _D, _D, _D, _D], ctypes.c_int),
                ("birthsim_tick_command", [_V, _V, _D, ctypes.c_double, _D, _D], ctypes.c_int),
                ("birthsim_tick_fault", [_V, _V, ctypes.c_int, ctypes.c_double, _D, _D], ctypes.c_int),
                ("birthsim_tick_stop", [_V], ctypes.c_int)):
            f = getattr(c, name)
            f.argtypes, f.restype = argtypes, restype
        self.loop_cfg = pack_cfg(cfg, lib)
        self.sense = drv.checked("sense", sensing.pack(sensing.PressureSensor(), sensing.Tracker(), cfg.estimator),
                                 L.SENSE.size)
        self.p = drv.checked("p_ctl", p, drv.n_params)
        self.valve_map = drv.valve_map("map_ctl", valve_map)
        self._cfg = _Cfg(*(a.ctypes.data_as(_D) for a in (self.loop_cfg, self.sense, self.p, self.valve_map)))
        self.state = np.zeros(int(c.birthsim_tick_state_size()) // 8 + 1, dtype=np.float64)   # aligned for a double
        self.inp = np.zeros(L.TICK_IN.size)
        self.cmd = np.zeros(L.TICK_CMD.size)
        self.out = np.full(L.TICK_OUT.size, np.nan)
        self.events = np.zeros((L.TICK_EVENTS_MAX, L.TICK_EVENT.size))
        self._args = (ctypes.byref(self._cfg), self.state.ctypes.data_as(_V))
        self._ptrs = tuple(a.ctypes.data_as(_D) for a in (self.inp, self.cmd, self.out, self.events))
        if c.birthsim_tick_init(*self._args):
            raise ValueError("the control tick refuses its configuration (controller id, period or path points)")
        self.write_out_initial()

    def write_out_initial(self):
        """``out`` before the first tick: the target and schedule of the configuration, state WAIT."""
        o, c = self.out, self.loop_cfg
        o[L.TICK_OUT["state"]] = 0
        o[L.TICK_OUT["sched"]] = c[L.TICK_CFG["sched"]]
        o[L.TICK_OUT["target"]] = c[L.TICK_CFG[("x_cd", "y_cd", "K_pneud1", "K_pneud2")]]
        o[L.TICK_OUT[("active", "latched", "moving")]] = 0
        o[L.TICK_OUT["U"]] = c[L.TICK_CFG["u_safe"]]

    def tick(self) -> int:
        """One tick on :attr:`inp` and :attr:`cmd` (kind 0: none); fills :attr:`out` and :attr:`events`."""
        return self._c.birthsim_tick(*self._args, *self._ptrs)

    def command(self, t: float) -> int:
        """Apply :attr:`cmd` between ticks; fills the ``cmd_*`` elements of :attr:`out` and :attr:`events`."""
        inp, cmd, out, ev = self._ptrs
        return self._c.birthsim_tick_command(*self._args, cmd, float(t), out, ev)

    def fault(self, kind: str, t: float) -> int:
        """A fault found outside the tick (``internal``), applied as a tick of its own."""
        inp, cmd, out, ev = self._ptrs
        return self._c.birthsim_tick_fault(*self._args, L.FAULT_KINDS.index(kind), float(t), out, ev)

    def stop(self) -> int:
        """State STOP; the state before."""
        return self._c.birthsim_tick_stop(self._args[1])

    def get(self, name):
        """An element or group of :attr:`out` by name."""
        return self.out[L.TICK_OUT[name]]

    def n_events(self) -> int:
        v = self.out[L.TICK_OUT["n_events"]]
        return int(v) if v == v else 0


def check_message(what: str, chk, sched, controller: str) -> str:
    """The refusal of a path check (layout ``tick_check``), worded as :mod:`birthsim.workspace` and
    :mod:`birthsim.feasibility` word it.

    Parameters
    ----------
    what : str
        What was checked (``set``, ``ref``, ``arming move``).
    chk : ndarray
        The ``tick_check`` block.
    sched : ndarray
        The schedule checked (layout ``sched``).
    controller : str
        The controller's name.
    """
    T = L.TICK_CHECK
    code = CHECKS[int(chk[T["code"]])]
    x, y, q0, q1 = (float(chk[T[n]]) for n in ("x", "y", "q1", "q2"))
    value, index = chk[T["value"]], chk[T["index"]]
    if code == "pos_not_finite":
        return f"{what}: Cartesian position {np.array([x, y])} is not finite"
    # a move (ref, arming move) is checked along its path: the point named is the first that fails on the way
    where = "" if what == "set" else "the first failing point along the path, "
    if code == "no_ikm":
        return f"{what}: {where}(x_c, y_c) = ({x:.4f}, {y:.4f}) m has no inverse kinematics (eq. 4)"
    if code == "workspace":
        i = int(index)
        return (f"{what}: {where}(x_c, y_c) = ({x:.4f}, {y:.4f}) m: q = (y1, y2) = ({q0:.4f}, {q1:.4f}) m violates "
                f"{L.WORKSPACE_MARGIN_NAMES[i]} by {float(value):.4g}" + (" m" if i < 2 else ""))
    sched = np.asarray(sched, float)
    if code == "sched_not_finite":
        return f"{what}: schedule {dict(zip(L.SCHED.names, sched.tolist(), strict=True))} is not finite"
    if code == "k_clxy":
        return (f"{what}: K_clxy = {value:g} N/m, but the {controller} controller renders "
                f"diag(K_clx, K_cly) through eq. (67) (bound: K_clxy = 0)")
    if code == "negative":
        name = L.SCHED.names[int(index)]
        return f"{what}: {outside_bounds(name, value)}"
    m = np.asarray(chk[T["margins"]], float)
    K_cart, B_cl = sched[L.SCHED["K_cart"]], sched[L.SCHED["B_cl"]]
    if code == "eq64":
        return (f"{what}: " + eq64_violations(m[:L.TUNING_MARGINS.size], chk[T["K_cl1"]], chk[T["K_cl2"]], B_cl)
                + f" (K_clx = {K_cart[0]:g}, K_cly = {K_cart[1]:g} N/m, "
                f"B_cl1 = {B_cl[0]:g}, B_cl2 = {B_cl[1]:g} N s/m at y = ({q0:.4f}, {q1:.4f}) m)")
    entry = controller_table.lookup(controller)
    lay = getattr(L, entry.margins.upper())
    return (f"{what}: the {controller} controller refuses "
            + ", ".join(f"{n} = {v:g} {L.SCHED.unit(n)}" for n, v in zip(L.SCHED.names, sched, strict=True))
            + f" at y = ({q0:.4f}, {q1:.4f}) m: {margin_violations(m[:lay.size], lay)}")
