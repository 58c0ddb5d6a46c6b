"""What a rig measures, configured once: the sensor chain and the estimator, run in C.

The models live in ``generated/birthsim_sense.c`` (copied from ``codegen/c/``), one
implementation for the simulator, the simulated rig and the control loop:

- **valve spool lag**: first order, ``tau_valve`` of the plant's parameters (NOTES 1);
- **pressure chain** (:class:`PressureSensor`): Honeywell 40PC100G2A line with, per sensor
  and drawn once, a null offset, a span error, a nonlinearity (BFSL) and a hysteresis,
  then white noise, clipping, ADC quantization (NOTES 3).  A vented tare removes the
  offset only;
- **tracker** (:class:`Tracker`): the end-effector pose at ``rate_hz`` with ``latency``,
  plus a static-accuracy error that depends on the position only (a smooth seeded field
  of ``accuracy_rms`` RMS over the box, correlation length ``accuracy_length``), plus a
  white noise of ``noise_rms`` per sample, the resolution (NOTES 3);
- **estimator** (:class:`EstimatorSettings`): piston positions and velocities from the
  tracker's poses (IKM, eqs. 4, 10) at the control rate; ``rt/estimator.py`` derives it.

This module holds their settings (typed schemas of :mod:`birthsim.settings`: unit, default,
bounds, doc and source per key), :func:`pack` of them into the C configuration vector
(layout ``sense`` of :mod:`birthsim_models.layout`), and :class:`RigSensors` /
:class:`CEstimator`, handles on the two C states (allocated once, one foreign call per tick).

A scenario's ``[sensors]`` table is :class:`Sensors`: ``mode = "ideal"`` (default: the
controller sees the exact state, as in the paper's simulations) or ``"rig"``.
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass

import numpy as np

from birthsim_models import layout as L

from . import settings
from .settings import Invalid, setting, table

PSI = 6894.757293168  # Pa per psi (exact by definition of the pound-force and inch)
U_CLOSED = 5.0        # V, MPYE set-point of the closed mid position (NOTES 2 [pub]: 5 V = flow blocked)
# A link or a tracker that stops is noticed within this; meanwhile the valves act on stale
# set-points: at 0.5 m/s a piston covers 5 cm in 0.1 s, a quarter of the 0.2 m stroke l1
# (paper T3).  Bounds the tracker's latency here and the loop's sensor_timeout,
# tracker_timeout (8 samples at 80 Hz) and the rig's command_timeout (rt/config.py).
TIMEOUT_MAX = 0.1     # s
SENSOR_V = (0.0, 5.0)  # V, a 5 V ratiometric output (datasheet)
ESTIMATORS = ("alpha_beta", "kalman")
FIELD_TERMS_MAX = 64  # cosine terms per axis the C state holds (BIRTHSIM_TRACKER_FIELD_MAX, birthsim_sense.h)
MODES = ("ideal", "rig")


class SensingError(settings.SettingError):
    """A sensing setting that the tables refuse."""


_Table = settings.schema_base(SensingError)


@dataclass(frozen=True)
class PressureSensor(_Table):
    """Honeywell 40PC100G2A gauge sensor + the board's ADC: Pa <-> volts (NOTES 3).

    Transfer function (datasheet, ratiometric at 5 V supply)::

        V = v_zero + v_span * (P_abs - P_atm) / span_pa

    The rig model draws per sensor, once per run, the four static errors this family is
    specified by (its total error band is offset, span, nonlinearity, hysteresis and thermal
    effects together, NOTES 3; Honeywell's technical note "Total Error Band Specification for
    Honeywell Heavy Duty Pressure Transducers", studylib.net/doc/18476296, lists the same
    components), each uniform within its bound (hysteresis: a half-width in
    ``[0, hysteresis]``); with ``u = (P - P_atm) / span_pa``::

        V = v_zero + v_span (u (1 + g) + n (6 u^2 - 6 u + 1) - h z 4 u (1 - u)) + offset

    (``6 u^2 - 6 u + 1``: a quadratic bow's residual from its best straight line over the
    span, 1 at both ends; ``4 u (1 - u)``: the hysteresis loop closes at both ends; ``z``
    in [-1, 1] turns with the sign of the pressure's change over ``hysteresis_width`` of the
    span: a rising pressure reads low), then white noise, clipping at the output's
    saturation levels and quantization by the ADC.  A vented tare (``u = 0``) removes the
    offset (and ``n`` at zero), not the span error, the rest of the bow or the hysteresis.
    The loop inverts the nominal line and refuses outputs outside ``[v_valid_lo,
    v_valid_hi]`` (a saturated sensor or a broken wire reads there: the validator keeps the
    saturation levels outside that window).

    The bounds' defaults: NOTES 3 gives the family's accuracy as about 0.2 % [pub,
    secondary]; the 40PC datasheet's own table of span, nonlinearity and hysteresis was not
    at hand, so each is given that whole 0.2 % of the span (an upper reading: Honeywell's
    "accuracy" combines nonlinearity, hysteresis and repeatability).  Set them from your
    sensors' datasheet or calibration.
    """

    span_pa: float = setting(100.0 * PSI, "Pa", (1e4, 1e7), "full-scale span, 0-100 psi gauge (bounds: 0.1-100 bar)",
                             "[pub] Honeywell 40PC100G2A")
    v_zero: float = setting(0.5, "V", SENSOR_V, "output at 0 psi gauge", "[pub] datasheet, 0.5-4.5 V")
    v_span: float = setting(4.0, "V", SENSOR_V, "output from 0 to 100 psi", "[pub] datasheet", open="lo")
    accuracy: float = setting(0.002, "-", (0.0, 0.05), "null offset bound (the error at 0 gauge, which a vented "
                              "tare removes), fraction of span (5 %: ten times the datasheet's)",
                              "[pub, secondary] NOTES 3 (0.2 %)")
    span_error: float = setting(0.002, "-", (0.0, 0.05), "span (gain) error bound, fraction of the span (5 %: "
                                "ten times the datasheet's)",
                                "[est] NOTES 3's 0.2 % accuracy, given to this term whole")
    nonlinearity: float = setting(0.002, "-", (0.0, 0.05), "nonlinearity bound, best-fit straight line, fraction "
                                  "of the span", "[est] NOTES 3's 0.2 % accuracy, given to this term whole")
    hysteresis: float = setting(0.002, "-", (0.0, 0.05), "hysteresis bound: half the gap between the rising and "
                                "the falling reading at mid-span, fraction of the span",
                                "[est] NOTES 3's 0.2 % accuracy, given to this term whole")
    hysteresis_width: float = setting(0.05, "-", (0.0, 1.0), "change of pressure over which a reversal's "
                                      "hysteresis develops (1 - 1/e of it), fraction of the span (0.34 bar)",
                                      "[own] a few tenths of a bar: the chambers' pressure swings in a push")
    noise_v_rms: float = setting(1.0e-3, "V", (0.0, 0.1), "white output noise, RMS (about 170 Pa; 0.1 V: a broken "
                                 "sensor)", "[est]")
    v_sat_lo: float = setting(0.25, "V", SENSOR_V, "lowest output the amplifier can drive", "[est]")
    v_sat_hi: float = setting(4.75, "V", SENSOR_V, "highest output", "[est]")
    adc_bits: int = setting(16, "bits", (8, 24), "ADC resolution (8-24 bits: control boards' ADCs)",
                            "[pub] dSPACE MicroLabBox ADC class 1")
    adc_range_v: float = setting(20.0, "V", (0.0, 40.0), "ADC full range (+/-10 V; at most +/-20 V)",
                                 "[pub] dSPACE MicroLabBox", open="lo")
    v_valid_lo: float = setting(0.30, "V", SENSOR_V, "below: broken wire / sensor fault",
                                "[own] 0.66 bar abs, not reachable by the chambers")
    v_valid_hi: float = setting(4.60, "V", SENSOR_V, "above: over range / sensor fault",
                                "[own] 8.07 bar abs, above the 7 bar supply")

    def validate(self):
        # a saturated output (broken wire, over range) must read as a sensor fault
        if not self.v_sat_lo < self.v_valid_lo < self.v_valid_hi < self.v_sat_hi:
            raise Invalid(f"need {{0}} < {{1}} < {{2}} < {{3}} (a saturated output must read as a fault); got "
                          f"{self.v_sat_lo:g} V, {self.v_valid_lo:g} V, {self.v_valid_hi:g} V, {self.v_sat_hi:g} V",
                          "v_sat_lo", "v_valid_lo", "v_valid_hi", "v_sat_hi")

    @property
    def lsb_v(self) -> float:
        """ADC quantization step (V)."""
        return self.adc_range_v / 2 ** self.adc_bits

    def volts(self, P_abs, P_atm):
        """Ideal sensor output (V) for absolute pressure(s) ``P_abs`` (Pa)."""
        return self.v_zero + self.v_span * (P_abs - P_atm) / self.span_pa

    def pascal(self, volts, P_atm):
        """Absolute pressure (Pa) from the sensor output(s) ``volts`` (V): the inverse line."""
        return P_atm + (volts - self.v_zero) * self.span_pa / self.v_span


@dataclass(frozen=True)
class Tracker(_Table):
    """Trackstar (Ascension) magnetic tracker of the end-effector pose (NOTES 3).

    Two errors, modelled apart as a magnetic tracker's vendor describes them (NOTES 3):

    - the **static accuracy** (``accuracy_rms``): an error that depends on where the sensor
      is and repeats when it returns there (the Ascension FAQ "What is the expected range
      of errors?", experts123.com/q/what-is-the-expected-range-of-errors.html: "static
      errors ... if you move away from a location and return to it, the sensor will always
      measure the same error at this location").  Per axis a seeded smooth field over the
      Cartesian plane, a sum of ``accuracy_terms`` random cosines whose covariance is, in
      expectation, exp(-r^2 / (2 L^2)) with L = ``accuracy_length``, scaled to
      ``accuracy_rms`` RMS (mean removed) over the box ``box_x_*`` x ``box_y_*``
      (``birthsim_sense.c``).  A plateau held still reads a bias from it, not noise; its
      slope, RMS ``accuracy_rms / accuracy_length`` per direction, scales a deflection
      measured from the rest;
    - the **resolution** (``noise_rms``): white, per sample and axis.

    The same seed gives the same field (its own generator, so the field does not shift the
    noise's draws).  ``noise_rms`` kept its name and its meaning (white noise per sample)
    but not its default: 1.4 mm before this model, now the resolution.  A scenario that
    sets ``noise_rms = 1.4e-3`` still loads and gets that white noise on top of the field.
    """

    rate_hz: float = setting(80.0, "Hz", (1.0, 1000.0), "update rate (adjustable, up to rate_max_hz; 1 kHz: "
                             "beyond magnetic trackers)",
                             "[est] NOTES 3 \"about 80 Hz by default\"")
    rate_max_hz: float = setting(250.0, "Hz", (1.0, 1000.0), "highest update rate",
                                 "[est] NOTES 3 \"up to about 250 Hz\"")
    noise_rms: float = setting(0.5e-3, "m", (0.0, 0.01), "white noise per sample and axis, RMS: the resolution "
                               "(1 cm: no usable pose in a workspace of a few cm)",
                               "[est] NOTES 3 \"about 0.5 mm at 30 cm\"")
    accuracy_rms: float = setting(1.4e-3, "m", (0.0, 0.01), "static accuracy: RMS per axis, over the box, of the "
                                  "error that depends on the position only", "[est] NOTES 3 \"about 1.4 mm RMS\", "
                                  "read per axis (if it is the RMS of the 3-D error's length: 1.4 / sqrt(3) = 0.81 mm)")
    accuracy_length: float = setting(0.1, "m", (0.02, 10.0), "correlation length of the static-accuracy field "
                                     "(10 m: a nearly constant error, which the registration removes)",
                                     "[est] distortion by metal varies over the distance to the metal: the rig's "
                                     "steel cylinders and frame lie within about 0.1 m of the sensor")
    accuracy_terms: int = setting(32, "-", (1, FIELD_TERMS_MAX), "random cosine terms per axis of the field "
                                  "(64: the C state's room, BIRTHSIM_TRACKER_FIELD_MAX)",
                                  "[own] enough for a near-Gaussian field; "
                                  "its RMS is scaled over the box exactly")
    box_x_lo: float = setting(0.25, "m", (0.0, 1.0), "box over which the field has its RMS: lowest x_c",
                              "[own] the paper's and the review's poses lie in x_c 0.28-0.42 m")
    box_x_hi: float = setting(0.45, "m", (0.0, 1.0), "highest x_c", "[own]")
    box_y_lo: float = setting(-0.08, "m", (-1.0, 1.0), "lowest y_c", "[own] y_c -0.07 to 0.03 m")
    box_y_hi: float = setting(0.05, "m", (-1.0, 1.0), "highest y_c", "[own]")
    latency: float = setting(5.0e-3, "s", (0.0, TIMEOUT_MAX), "measurement to availability (at most the loop's "
                             "largest tracker_timeout)", "[est] no published value at hand")

    def validate(self):
        if not self.rate_hz <= self.rate_max_hz:
            raise Invalid(f"{{0}} = {self.rate_hz:g} Hz is above {{1}} = {self.rate_max_hz:g} Hz",
                          "rate_hz", "rate_max_hz")
        if not self.box_x_lo < self.box_x_hi:
            raise Invalid(f"{{0}} = {self.box_x_lo:g} m must be below {{1}} = {self.box_x_hi:g} m",
                          "box_x_lo", "box_x_hi")
        if not self.box_y_lo < self.box_y_hi:
            raise Invalid(f"{{0}} = {self.box_y_lo:g} m must be below {{1}} = {self.box_y_hi:g} m",
                          "box_y_lo", "box_y_hi")


@dataclass(frozen=True)
class EstimatorSettings(_Table):
    """The loop's position/velocity estimator (``rt/estimator.py``; C: ``birthsim_estimate``)."""

    kind: str = setting("kalman", "-", None, "kalman: an extended Kalman filter on the plant model driven by the "
                        "measured pressures; alpha_beta: a constant-velocity tracker per joint, poles from "
                        "bandwidth_hz (rt/estimator.py)", "[own] docs/findings.md (rig sensing: the bias of "
                        "alpha_beta)", choices=ESTIMATORS)
    bandwidth_hz: float = setting(12.0, "Hz", (0.1, 200.0), "double pole of the alpha-beta tracker",
                                  "[own] tuned, see rt/estimator.py")
    v_max: float = setting(2.0, "m/s", (1e-3, 20.0), "velocity estimate clamp", "[own] well above the robot's speeds")
    dt_min: float = setting(1e-4, "s", (1e-6, 1e-2), "shortest sample interval used in the gains (guards a "
                            "duplicate)", "[own] one plant step", open="lo")
    dt_max: float = setting(0.1, "s", (1e-3, 1.0), "a longer gap between samples restarts the estimator",
                            "[own] 8 samples at 80 Hz")
    sigma_pos: float = setting(1.4e-3, "m", (1e-6, 0.01), "Kalman: the weight of a tracker sample, as a white noise "
                               "per axis, RMS.  Not the resolution (0.5 mm): with q_acc and q_dist as tuned, 0.5 mm "
                               "widens the filter and doubles its velocity error; 1.4 mm also covers the "
                               "static-accuracy field, which the filter cannot tell from motion",
                               "[own] measured, docs/findings.md (rig sensing)")
    q_acc: float = setting(0.3, "m/s^1.5", (0.0, 1e3), "Kalman: white acceleration noise on the velocity, per "
                           "sqrt(s) (what the model misses at once)", "[own] tuned, docs/findings.md")
    q_dist: float = setting(20.0, "m/s^2.5", (0.0, 1e5), "Kalman: white rate noise of the unexplained acceleration "
                            "d, per sqrt(s) (how fast an external force may change)", "[own] tuned, docs/findings.md")
    init_v: float = setting(0.1, "m/s", (1e-6, 20.0), "Kalman: initial velocity standard deviation",
                            "[own] the robot starts near rest", open="lo")
    init_d: float = setting(50.0, "m/s^2", (1e-6, 1e4), "Kalman: initial standard deviation of d",
                            "[own] 100 N on 2 kg", open="lo")
    v_sgn: float = setting(0.003, "m/s", (1e-5, 1.0), "Kalman: sgn(v) of the predicted Coulomb friction -> "
                           "tanh(v / v_sgn), softer than the controllers' (models/estimation.py)",
                           "[own] tuned, docs/findings.md")


@dataclass(frozen=True)
class Sensors(_Table):
    """A scenario's ``[sensors]``: what the controller sees in the simulator."""

    mode: str = setting("ideal", "-", None, "ideal: the exact state (the paper's simulations); rig: the sensor "
                        "chain and the estimator below", "[own]", choices=MODES)
    spool: bool = setting(True, "-", None, "under rig sensing, the valve spool lag tau_valve of the plant's "
                          "parameters", "NOTES 1 [pub]")
    tare_samples: int = setting(500, "-", (0, 100000), "readings averaged to zero the pressure sensors before the "
                                "run, chambers vented (at the plant's P_atm); 0: no tare", "[own] 0.5 s at 1 kHz: "
                                "the offset known to 1/sqrt(500) of the noise")
    pressure: PressureSensor = table(PressureSensor, "the pressure chain")
    tracker: Tracker = table(Tracker, "the tracker")
    estimator: EstimatorSettings = table(EstimatorSettings, "the estimator")


def pack(pressure: PressureSensor, tracker: Tracker, estimator: EstimatorSettings, spool: bool = True) -> np.ndarray:
    """The C configuration vector (layout ``sense``) of these settings."""
    return L.SENSE.pack({
        "spool": float(bool(spool)), "u_closed": U_CLOSED,
        "p_span": pressure.span_pa, "p_v_zero": pressure.v_zero, "p_v_span": pressure.v_span,
        "p_accuracy": pressure.accuracy, "p_span_err": pressure.span_error, "p_nonlin": pressure.nonlinearity,
        "p_hyst": pressure.hysteresis, "p_hyst_w": pressure.hysteresis_width,
        "p_noise": pressure.noise_v_rms, "p_sat_lo": pressure.v_sat_lo,
        "p_sat_hi": pressure.v_sat_hi, "p_lsb": pressure.lsb_v,
        "tr_period": 1.0 / tracker.rate_hz, "tr_noise": tracker.noise_rms, "tr_latency": tracker.latency,
        "tr_acc_rms": tracker.accuracy_rms, "tr_acc_len": tracker.accuracy_length,
        "tr_acc_terms": float(tracker.accuracy_terms), "tr_box_x_lo": tracker.box_x_lo,
        "tr_box_x_hi": tracker.box_x_hi, "tr_box_y_lo": tracker.box_y_lo, "tr_box_y_hi": tracker.box_y_hi,
        "est_kind": float(ESTIMATORS.index(estimator.kind)), "est_bandwidth": estimator.bandwidth_hz,
        "est_v_max": estimator.v_max, "est_dt_min": estimator.dt_min, "est_dt_max": estimator.dt_max,
        "est_sigma_pos": estimator.sigma_pos, "est_q_acc": estimator.q_acc, "est_q_dist": estimator.q_dist,
        "est_init_v": estimator.init_v, "est_init_d": estimator.init_d, "est_v_sgn": estimator.v_sgn})


def pack_sensors(s: Sensors) -> np.ndarray:
    """:func:`pack` of a scenario's ``[sensors]``."""
    return pack(s.pressure, s.tracker, s.estimator, s.spool)


def _buffer(cdll, what: str) -> np.ndarray:
    n = int(getattr(cdll, f"birthsim_{what}_size")())
    return np.zeros(n, dtype=np.uint8)


def _bind(lib, who: str, cfg, p_name: str, p, state: str):
    """(driver, CDLL, checked cfg, checked p, a new C state buffer) for a handle on a C state of birthsim_sense.h."""
    drv = lib.driver
    if drv is None:
        raise RuntimeError(f"{who} needs the compiled library (birthsim.load()), not the CasADi path")
    return (drv, drv.cdll, drv.checked("sense", cfg, L.SENSE.size), drv.checked(p_name, p, drv.n_params),
            _buffer(drv.cdll, state))


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(ctypes.c_void_p)


class RigSensors:
    """The C state of the rig's sensors and valves (``birthsim_sensors``), with its buffers.

    ``tick(U, n_sub, h)`` is one foreign call: the spool follows ``U``, the plant ``x``
    advances with the force ``fext`` held (both arrays owned here, written in place),
    the tracker samples, the sensors are read into ``volts``, ``pose``, ``age``, ``seq``.
    ``valve_map``: the plant's valve map (:class:`birthsim.valve_maps.ValveMap`, a path or a
    packed vector; None: the synthesized map).
    """

    def __init__(self, lib, cfg: np.ndarray, seed: int, p_plant: np.ndarray, x: np.ndarray, valve_map=None):
        drv, self._c, self.cfg, self.p, self.state = _bind(lib, "rig sensing", cfg, "p_plant", p_plant, "sensors")
        self.valve_map = drv.valve_map("map_plant", valve_map)
        self.x = drv.checked("x", x, L.STATE.size, writeable=True)
        self.U = np.zeros(L.VOLTAGES.size)
        self.U_applied = np.zeros(L.VOLTAGES.size)
        self.fext = np.zeros(L.FORCE.size)
        self.volts = np.zeros(4)
        self.pose = np.zeros(2)
        self._age = ctypes.c_double(0.0)
        self._seq = ctypes.c_long(0)
        D = ctypes.POINTER(ctypes.c_double)
        self._args = [_ptr(self.state), self.cfg.ctypes.data_as(D)]
        self._tail = [self.p.ctypes.data_as(D), self.valve_map.ctypes.data_as(D), self.x.ctypes.data_as(D),
                      self.U.ctypes.data_as(D),
                      self.fext.ctypes.data_as(D), self.U_applied.ctypes.data_as(D), self.volts.ctypes.data_as(D),
                      self.pose.ctypes.data_as(D), ctypes.byref(self._age), ctypes.byref(self._seq)]
        rc = self._c.birthsim_sensors_init(_ptr(self.state), self.cfg.ctypes.data_as(D), ctypes.c_uint64(seed),
                                           self.p.ctypes.data_as(D), self.x.ctypes.data_as(D))
        if rc:
            c = self.cfg
            raise SensingError(f"the sensing configuration cannot be served: the tracker's samples in flight (latency "
                               f"{c[L.SENSE['tr_latency']]:g} s at {1 / c[L.SENSE['tr_period']]:g} Hz) exceed the C "
                               f"buffer, or tr_acc_terms = {c[L.SENSE['tr_acc_terms']]:g} is outside [1, "
                               f"{FIELD_TERMS_MAX}], or the field's box or length is empty")
        self._read()

    def read(self) -> None:
        """Read the sensors again at the current state (new noise) into ``volts``, ``pose``, ``age``, ``seq``."""
        self._read()

    def _read(self):
        D = ctypes.POINTER(ctypes.c_double)
        self._c.birthsim_sensors_read(_ptr(self.state), self.cfg.ctypes.data_as(D), self.p.ctypes.data_as(D),
                                      self.x.ctypes.data_as(D), self.volts.ctypes.data_as(D),
                                      self.pose.ctypes.data_as(D), ctypes.byref(self._age), ctypes.byref(self._seq))

    def tick(self, n_sub: int, h: float) -> int:
        """Advance one rig interval with ``self.U`` and ``self.fext``; status of birthsim_sim.h (0: ok)."""
        return int(self._c.birthsim_rig_tick(*self._args, int(n_sub), float(h), *self._tail))

    def field(self, pos) -> np.ndarray:
        """The tracker's static-accuracy error (m, x and y) at the pose(s) ``pos`` (..., 2): no noise, no draw."""
        pos = np.asarray(pos, float)
        flat = np.ascontiguousarray(pos.reshape(-1, 2))
        out = np.empty_like(flat)
        D = ctypes.POINTER(ctypes.c_double)
        for i in range(len(flat)):
            self._c.birthsim_tracker_field(_ptr(self.state), flat[i].ctypes.data_as(D), out[i].ctypes.data_as(D))
        return out.reshape(pos.shape)

    def draws(self) -> dict:
        """What the sensors drew at init (``birthsim_sensors_draws``): per pressure sensor ``offset`` (V),
        ``span_error``, ``nonlinearity``, ``hysteresis`` (fractions of the span); the field's ``amp``, ``mean``
        (per axis) and ``terms`` (axis, term, (w_x, w_y, phase))."""
        buf = np.zeros(20 + 6 * FIELD_TERMS_MAX)
        n = int(self._c.birthsim_sensors_draws(_ptr(self.state), buf.ctypes.data_as(ctypes.POINTER(ctypes.c_double))))
        v = buf[:n]
        return {"offset": v[0:4], "span_error": v[4:8], "nonlinearity": v[8:12], "hysteresis": v[12:16],
                "amp": v[16:18], "mean": v[18:20], "terms": v[20:].reshape(2, -1, 3)}

    @property
    def age(self) -> float:
        return self._age.value

    @property
    def seq(self) -> int:
        return self._seq.value


def tare(rig: "RigSensors", est: "CEstimator", n: int) -> None:
    """Zero the pressure sensors of ``est`` from ``n`` readings of ``rig`` at its current (vented) state."""
    D = ctypes.POINTER(ctypes.c_double)
    rig._c.birthsim_tare(_ptr(rig.state), _ptr(est.state), rig.cfg.ctypes.data_as(D), rig.p.ctypes.data_as(D),
                         rig.x.ctypes.data_as(D), int(n))


class CEstimator:
    """The C state of the loop's estimator (``birthsim_estimator``): one call per tick."""

    def __init__(self, lib, cfg: np.ndarray, p_ctl: np.ndarray):
        _, self._c, self.cfg, self.p, self.state = _bind(lib, "the estimator", cfg, "p_ctl", p_ctl, "estimator")
        self.meas = np.full(L.MEAS.size, np.nan)
        self.q_sample = np.full(2, np.nan)
        self.P = np.full(4, np.nan)
        self.pose = np.zeros(2)
        D = ctypes.POINTER(ctypes.c_double)
        self._pd = [p.ctypes.data_as(D) for p in (self.cfg, self.p)]
        self._pose_p = self.pose.ctypes.data_as(D)
        self._P_p, self._meas_p, self._q_p = (a.ctypes.data_as(D) for a in (self.P, self.meas, self.q_sample))
        self.reset()

    def reset(self) -> None:
        self._c.birthsim_estimator_reset(_ptr(self.state))

    def step(self, t: float, P, pose=None, t_meas: float = 0.0, seq: int = 0) -> bool:
        """``meas`` at ``t`` from pressures ``P`` and, if given, a tracker sample; True if finite."""
        self.P[:] = P
        if pose is not None:
            self.pose[:] = pose
        return bool(self._c.birthsim_estimate(_ptr(self.state), *self._pd, self._pose_p if pose is not None else None,
                                              float(t_meas), int(seq), float(t), self._P_p, self._meas_p, self._q_p))
