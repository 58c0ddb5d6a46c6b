"""Every number of the real-time layer, named, with its unit and its source.

Tags as in ``docs/NOTES.md``: **[pub]** published (source given), **[paper]** the
paper, **[est]** an engineering estimate (a parameter, never a hidden constant), **[own]** a
design choice of this layer (a safety bound or a software setting), with the reason.

Three typed configurations, each a frozen dataclass with ``--set key=value`` overrides
(:func:`override`; an unknown key or a value of the wrong type is an error):

- :class:`PressureSensor`: the Honeywell 40PC100G2A chain (NOTES 3) and the ADC behind it;
- :class:`Tracker`: the Trackstar magnetic tracker (NOTES 3);
- :class:`RigConfig`: the simulated rig process (plant step, rates, sensors, watchdog);
- :class:`LoopConfig`: the control loop (rate, watchdog bounds, limits, estimator, log).

The plant's own physical parameters (areas, masses, the valve lag ``tau_valve``) stay in
:mod:`birthsim_models.params`; this module holds only what the hardware loop adds.
"""
from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field

PSI = 6894.757293168  # Pa per psi (exact by definition of the pound-force and inch)

# The MPYE set-point range and its closed mid position (NOTES 2 [pub]: 0-10 V, 5 V = flow
# blocked); the safe state of both sides of the link.
U_MIN, U_MAX, U_SAFE = 0.0, 10.0, 5.0   # V
INJECT_DELAY = 0.05    # s, default extra latency of the rig's "delay" fault injection  [own]
INJECT_RANGE_V = 4.9   # V, sensor output of the "range" fault injection: above v_valid_hi  [own]


@dataclass(frozen=True)
class PressureSensor:
    """Honeywell 40PC100G2A gauge sensor + the board's ADC: Pa <-> volts (NOTES 3).

    Transfer function (datasheet, ratiometric at 5 V supply)::

        V = v_zero + v_span * (P_abs - P_atm) / span_pa

    The rig model adds a per-sensor static offset (accuracy), white noise, clipping at the
    output's saturation levels and quantization by the ADC; the loop inverts the line and
    refuses outputs outside ``[v_valid_lo, v_valid_hi]`` (a saturated sensor or a broken
    wire reads there).
    """

    span_pa: float = 100.0 * PSI       # Pa, 0-100 psi gauge                      [pub] Honeywell 40PC100G2A
    v_zero: float = 0.5                # V at 0 psi gauge                          [pub] datasheet, 0.5-4.5 V
    v_span: float = 4.0                # V from 0 to 100 psi                       [pub] datasheet
    accuracy: float = 0.002            # fraction of span, static error bound      [pub, secondary] NOTES 3 (0.2 %)
    noise_v_rms: float = 1.0e-3        # V RMS white output noise                  [est] (about 170 Pa)
    v_sat_lo: float = 0.25             # V, lowest output the amplifier can drive  [est]
    v_sat_hi: float = 4.75             # V, highest output                         [est]
    adc_bits: int = 16                 # bits                                      [pub] dSPACE MicroLabBox ADC class 1
    adc_range_v: float = 20.0          # V, full range (+/-10 V)                   [pub] dSPACE MicroLabBox
    v_valid_lo: float = 0.30           # V; below: broken wire / sensor fault      [own] 0.66 bar abs, not reachable by the chambers
    v_valid_hi: float = 4.60           # V; above: over range / sensor fault       [own] 8.07 bar abs, above the 7 bar supply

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
class Tracker:
    """Trackstar (Ascension) magnetic tracker of the end-effector pose (NOTES 3)."""

    rate_hz: float = 80.0              # Hz, update rate (default; adjustable)     [est] NOTES 3 "about 80 Hz by default"
    rate_max_hz: float = 250.0         # Hz, highest update rate                   [est] NOTES 3 "up to about 250 Hz"
    noise_rms: float = 1.4e-3          # m RMS per axis, white                     [est] NOTES 3 "about 1.4 mm RMS"
    latency: float = 5.0e-3            # s, measurement to availability            [est] no published value at hand


@dataclass(frozen=True)
class RigConfig:
    """The simulated rig process (``python -m birthsim.rig``)."""

    rate_hz: float = 1000.0            # Hz, rig tick (plant advance + one sensor packet)   [own] = control rate
    plant_step: float = 1.0e-4         # s, RK4 step inside birthsim_plant_advance           [est] NOTES 1 (0.1 ms)
    command_timeout: float = 0.05      # s without a valid command -> valves to 5 V          [own] 50 control periods
    max_catch_up: float = 0.5          # s; a longer stall is not integrated (plant paused)  [own] keeps one call bounded
    interlock_hold: float = 0.1        # s the rig keeps the safe state after an interlock   [own]
    stroke_switch_margin: float = 2.0e-3  # m before a stroke end: end-of-stroke switch opens  [own] reed switches
    p_interlock: float = 7.5e5         # Pa abs measured above which the rig goes safe       [own] supply + 0.5 bar
    seed: int = 0                      # RNG seed of every sensor model                      [own] explicit, per STYLE 8
    # initial plant state: at rest at this Cartesian position, chambers at p0, T0 (NOTES 5, scenario 7.2)
    x0: float = 0.350                  # m, initial x_c                                      [paper] s7.2 reference
    y0: float = -0.005                 # m, initial y_c                                      [paper] s7.2 reference
    p0: float = 1.0e5                  # Pa abs in all four chambers                          [paper] T3 / NOTES 4
    T0: float = 298.0                  # K in all four chambers                               [paper] T3
    pressure: PressureSensor = field(default_factory=PressureSensor)
    tracker: Tracker = field(default_factory=Tracker)

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def n_sub(self) -> int:
        """Plant steps per rig tick (validated to be an integer in :func:`check_rig`)."""
        return int(round(self.period / self.plant_step))


@dataclass(frozen=True)
class LoopConfig:
    """The control loop (``python -m birthsim.loop``)."""

    rate_hz: float = 1000.0            # Hz, control rate                                    [est] NOTES 1 (1 ms ZOH)
    controller: str = "backstepping"   # backstepping | impedance                            [paper] s5 / s7
    # reference and schedule: the disturbance scenario 7.2 (NOTES 5)
    x_cd: float = 0.350                # m                                                   [paper] s7.2
    y_cd: float = -0.005               # m                                                   [paper] s7.2
    K_pneud1: float = 6000.0           # N/m                                                 [paper] s7.2
    K_pneud2: float = 3000.0           # N/m                                                 [paper] s7.2
    K_clx: float = 1500.0              # N/m                                                 [paper] s7.2
    K_cly: float = 1500.0              # N/m                                                 [paper] s7.2
    B_cl1: float = 250.0               # N s/m                                               [paper] s7.2
    B_cl2: float = 500.0               # N s/m                                               [paper] s7.2
    ref_speed: float = 0.05            # m/s, mean speed of a reference move                 [own] slow, haptic use
    ref_min_time: float = 0.5          # s, shortest reference move (also the K_pneud ramp)  [own]
    # watchdog bounds
    sensor_timeout: float = 0.02       # s without a valid sensor packet -> safe             [own] 20 rig periods
    packet_age_max: float = 0.02       # s, bound on a packet's age from the echoed command  [own] catches delayed links
    tracker_timeout: float = 0.05      # s, oldest acceptable tracker sample                 [own] 3 periods at 80 Hz + latency
    packet_fault_hold: float = 0.05    # s a malformed datagram keeps the packet fault active  [own] a burst is one episode
    arm_after: float = 0.05            # s of healthy data before the first arming           [own] estimator settles
    auto_recover: float = 0.0          # s of healthy data after a fault to re-arm; 0: latch [own] a real rig waits for `reset`
    # limits
    u_min: float = U_MIN               # V                                                   [pub] MPYE 0-10 V set-point (NOTES 2)
    u_max: float = U_MAX               # V                                                   [pub] NOTES 2
    u_safe: float = U_SAFE             # V, closed mid position                              [pub] NOTES 2
    stroke_margin: float = 5.0e-3      # m kept from each stroke end by the estimate         [own]
    p_min: float = 0.5e5               # Pa abs, below: sensor or model fault                [own] half an atmosphere
    p_max: float = 7.5e5               # Pa abs, above: over-pressure                        [own] supply 7 bar + 0.5 bar
    # state estimation (see estimator.py)
    est_bandwidth_hz: float = 12.0     # Hz, double pole of the alpha-beta position/velocity tracker  [own] tuned, see estimator.py
    est_v_max: float = 2.0             # m/s, velocity estimate clamp                        [own] well above the robot's speeds
    # real-time settings
    rt_priority: int = 10              # SCHED_FIFO priority where allowed; 0: do not ask     [own] sleeps, never spins: cannot starve the machine
    spin: float = 0.0                  # s of busy-wait before each deadline                 [own] 0: sleep only (shared cores)
    flush_interval: float = 0.1        # s between log flushes (what a crash may lose)       [own] a crash loses at most a fraction of a second
    fsync_interval: float = 1.0        # s between fsyncs by a helper thread; 0: none        [own]
    pressure: PressureSensor = field(default_factory=PressureSensor)

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz


class ConfigError(ValueError):
    """A configuration key or value that the tables refuse."""


def _convert(value: str, typ):
    if typ is bool:
        if value.lower() in ("1", "true", "yes", "on"):
            return True
        if value.lower() in ("0", "false", "no", "off"):
            return False
        raise ValueError(value)
    return typ(value)


def override(cfg, assignments: typing.Iterable[str]):
    """``cfg`` with ``key=value`` overrides; nested tables as ``pressure.noise_v_rms=2e-3``."""
    for item in assignments:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected key=value")
        key, value = (s.strip() for s in item.split("=", 1))
        cfg = _set(cfg, key.split("."), value, key)
    return cfg


def _set(cfg, path, value, full):
    names = {f.name: f for f in dataclasses.fields(cfg)}
    if path[0] not in names:
        raise ConfigError(f"unknown setting {full!r} for {type(cfg).__name__}; known: {', '.join(sorted(names))}")
    cur = getattr(cfg, path[0])
    if dataclasses.is_dataclass(cur):
        if len(path) == 1:
            raise ConfigError(f"{full!r} is a table; set one of its fields, e.g. {full}.{dataclasses.fields(cur)[0].name}")
        return dataclasses.replace(cfg, **{path[0]: _set(cur, path[1:], value, full)})
    if len(path) > 1:
        raise ConfigError(f"{full!r}: {path[0]} is not a table")
    typ = type(cur)
    try:
        new = _convert(value, typ)
    except ValueError:
        raise ConfigError(f"{full} = {value!r} is not a valid {typ.__name__}") from None
    if isinstance(new, float) and not math.isfinite(new):
        raise ConfigError(f"{full} = {value!r} is not finite")
    return dataclasses.replace(cfg, **{path[0]: new})


def parse_params(assignments: typing.Iterable[str]) -> dict[str, float]:
    """``NAME=VALUE`` plant/controller parameter overrides as numbers (validated by params.pack)."""
    out = {}
    for item in assignments:
        name, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"--param {item!r}: expected NAME=VALUE")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise ConfigError(f"--param {item!r}: {value!r} is not a number") from None
    return out


def check_rig(cfg: RigConfig) -> None:
    """The ratio of rig period to plant step is validated here, once (STYLE 7)."""
    ratio = cfg.period / cfg.plant_step
    if cfg.rate_hz <= 0 or cfg.plant_step <= 0 or abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
        raise ConfigError(f"rig period {cfg.period:g} s is not a whole number of plant steps of {cfg.plant_step:g} s")
    if not (0 < cfg.tracker.rate_hz <= cfg.tracker.rate_max_hz):
        raise ConfigError(f"tracker.rate_hz = {cfg.tracker.rate_hz:g} Hz outside (0, {cfg.tracker.rate_max_hz:g}] Hz")
    for name in ("command_timeout", "interlock_hold"):
        if getattr(cfg, name) <= 0:
            raise ConfigError(f"{name} = {getattr(cfg, name)!r} s must be positive")
    if cfg.tracker.noise_rms < 0 or cfg.tracker.latency < 0 or cfg.pressure.noise_v_rms < 0:
        raise ConfigError("noise levels and latency must be non-negative")


# Bounds of the loop settings that a bad value would turn into a crash or a weaker
# safety net: name -> (low, high, unit).  Voltages within the valve's 0-10 V set-point
# range (NOTES 2); pressures within 0-20 bar absolute; margins within half the shorter
# stroke (0.1 m, Table 1).
LOOP_BOUNDS = {
    "rate_hz": (1.0, 20000.0, "Hz"), "ref_speed": (1e-4, 1.0, "m/s"), "ref_min_time": (0.0, 60.0, "s"),
    "est_v_max": (1e-3, 20.0, "m/s"), "est_bandwidth_hz": (0.1, 200.0, "Hz"),
    "u_min": (0.0, 10.0, "V"), "u_max": (0.0, 10.0, "V"), "u_safe": (0.0, 10.0, "V"),
    "p_min": (0.0, 2e6, "Pa"), "p_max": (0.0, 2e6, "Pa"), "stroke_margin": (0.0, 0.05, "m"),
    "auto_recover": (0.0, 3600.0, "s"), "arm_after": (0.0, 60.0, "s"),
}


def check_loop(cfg: LoopConfig) -> None:
    for name, (lo, hi, unit) in LOOP_BOUNDS.items():
        v = getattr(cfg, name)
        if not (lo <= v <= hi):
            raise ConfigError(f"{name} = {v!r} {unit} is outside [{lo:g}, {hi:g}] {unit}")
    if not cfg.p_min < cfg.p_max:
        raise ConfigError(f"p_min = {cfg.p_min:g} Pa must be below p_max = {cfg.p_max:g} Pa")
    if not cfg.u_min < cfg.u_max:
        raise ConfigError(f"u_min = {cfg.u_min:g} V must be below u_max = {cfg.u_max:g} V")
    if cfg.controller not in ("backstepping", "impedance"):
        raise ConfigError(f"controller {cfg.controller!r}: backstepping or impedance")
    if not (cfg.u_min <= cfg.u_safe <= cfg.u_max):
        raise ConfigError("u_safe must lie in [u_min, u_max]")
    for name in ("sensor_timeout", "packet_age_max", "tracker_timeout", "flush_interval", "est_bandwidth_hz"):
        if getattr(cfg, name) <= 0:
            raise ConfigError(f"{name} = {getattr(cfg, name)!r} must be positive")
    if cfg.sensor_timeout < cfg.period:
        raise ConfigError("sensor_timeout shorter than one control period")
