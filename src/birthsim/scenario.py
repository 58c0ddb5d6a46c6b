"""Scenarios: a typed description of one simulation, read from TOML, with ``--set`` overrides.

A scenario file has these tables, each a frozen schema of :mod:`birthsim.settings` (every
key has a unit, a default, bounds, a doc and a source; an unknown key is an error that lists
the known ones; :func:`describe` lists them all):

- ``[scenario]`` (:class:`Header`): name, section (of the paper), description, duration,
  dt_plant, dt_control, seed, settle (tracking errors are measured after it);
- ``[initial]`` (:class:`Initial`): x_c, y_c, P (all four chambers), T;
- ``[reference]``: the Cartesian reference, ``type`` = ``constant`` | ``tracking`` | ``circle`` |
  ``file`` (your own samples t, x_c, y_c [, K_pneud1, K_pneud2] from a CSV or NPZ file,
  smoothed and differentiated as :mod:`birthsim.trajectory` says; from Python arrays:
  :meth:`birthsim.trajectory.FileReference.attach`);
- ``[kpneu]``: the pneumatic stiffness references, ``type`` = ``constant`` | ``random_steps``
  (with a file reference that has K_pneud columns, the file's instead: ``reference.kpneu``);
- ``[schedule]``: K_clx, K_cly, B_cl1, B_cl2, ``type`` = ``constant`` | ``periods``;
- ``[force]``: the end-effector force, ``type`` = ``none`` | ``plateaus`` (7.2) | ``hand`` (8.2);
- ``[load]`` (:class:`LoadCheck`): the static loads checked before a run (chamber pressures
  within [P_atm, P_s] less a margin, loaded poses inside the strokes), refused or warned;
- ``[sensors]`` (:class:`birthsim.sensing.Sensors`): what the controller sees, ``mode`` =
  ``ideal`` (the exact state, the paper's simulations; the default) | ``rig`` (the rig's
  sensor chain, valve spool lag and the loop's estimator, seeded by ``scenario.seed``);
- ``[params]`` and ``[ctl_params]``: overrides of the plant's and the controller's
  parameter vectors (names, units and bounds of :mod:`birthsim_models.params`);
- ``[sim]`` (:class:`Sim`): the plant's integrator, ``rk4`` (default) or ``imex``;
- ``[valves]`` (:class:`Valves`): the servovalve map files of the plant and of the
  controller (relative to the scenario file; default the synthesized map), read and
  checked with the scenario (:mod:`birthsim.valve_maps`).

A variant table has one schema per ``type``; a key of another variant is refused.  An
absent table or key takes its default (the values of the paper's section 7.2 unless the
doc says otherwise); only ``scenario.name`` has none.

``--set table.key=value`` overrides one entry (``--set duration=20`` is short for
``scenario.duration``); values are parsed as TOML.  Consumers read typed attributes:
``sc.scenario.duration``, ``sc.reference.type``, ``sc.force.F_x``.
"""
from __future__ import annotations

import operator
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Mapping

import numpy as np

from birthsim_models import layout as _layout
from birthsim_models import params as _params

from . import inputs, settings, trajectory, valve_maps as valve_mod
from .errors import ScenarioError
from .sensing import Sensors
from .settings import REQUIRED, Invalid, param_table, setting, table, variant

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"

# Bounds shared by several keys, each with its reason ([own]: a choice of this module).
POSITION = (-1.0, 1.0)       # m: a box around the robot (links of 0.48-0.64 m, paper T3); the workspace
                             # itself is the model's, checked before a run (sim.prepare, sim.initial_state)
SPEED_MAX = 1.0              # m/s, reference speeds: a haptic trainer moves far slower   [own]
K_PNEUD_MAX = 3.0e4          # N/m, largest pneumatic stiffness reference: 5x the paper's 6000 N/m   [own]
K_PNEUD = settings.Bounds(0.0, K_PNEUD_MAX, lo_open=True)   # N/m: positive (chamber pressures are)
K_CL_MAX = 1.0e6             # N/m, closed-loop stiffness: a sanity bound; feasibility is eq. (64)'s   [own]
B_CL_MAX = 1.0e5             # N s/m, closed-loop damping: likewise   [own]
# N: above the cylinders' 295 N at 6 bar (paper T1) a force can only drive the robot into a stroke
# end; 500 N leaves room for divergence studies without end stops   [own]
F_MAX = 500.0
# The load check (birthsim.feasibility.check_load): the share of the usable pressure range P_s - P_atm kept
# below the supply by the chamber pressures a static load needs.  Near the supply the valve's fill flow vanishes
# (subsonic, 0 at P = P_s): a force loop asked to hold a chamber there has no authority left to settle.
# 5 % of 6 bar = 30 kPa (a bound of 670 kPa at 7 bar): the run at (0.28, -0.03) m with 1200 N/m reached
# 678 of 700 kPa and never settled; the hand scenario's y push, predicted at 703 kPa for the full-model
# controller, holds N1 at 691 kPa with E_y = +7.7 % (docs/findings.md, static loads).
LOAD_MARGIN = 0.05
# ... and above the atmosphere: the vent side is a hard floor (a chamber at rest cannot go below P_atm), but
# measured runs settle close to it: the full-model controller's two-axis plateau of gain_grid's K_cl = 1000 N/m
# (predicted N1 115 kPa, 2.5 % of the range above P_atm) held N1 at 117 kPa with E within 1 %; so 0 by default.
LOAD_MARGIN_ATM = 0.0
LOAD_MARGIN_BOUNDS = (0.0, 0.45)        # -: 0 (the bare range) to 0.45 (a tenth of the range left)
LOAD_CHECKS = ("refuse", "warn")
# A norm bound |F| <= force_max is checked in LOAD_DIRECTIONS directions evenly spaced on the circle (15 degrees
# apart: the pressures vary as cos of the angle near the worst direction, so the worst is missed by at most
# 1 - cos(7.5 deg) = 0.9 % of the force)   [own]
LOAD_DIRECTIONS = 24
DURATION_MAX = 3600.0        # s: an hour of simulated time is 3.6e6 control periods (a log of GBs)   [own]
SLOW_MAX = 60.0              # s, ramps and time constants: six of the paper's 10 s periods; longer is a unit slip
DT_PLANT = (1e-6, 1e-3)      # s: up to the valve lag tau_valve = 1.4 ms (RK4 stability); below 1 us a run takes days
DT_CONTROL = (1e-5, 1e-2)    # s: gains up to 200 1/s (paper s7) need C dt well below 1   [own]
SEED_MAX = 2**63 - 1         # an int64: portable through JSON, CSV and C
INITIAL_P = (0.0, 2e6)       # Pa, absolute: the initial chamber pressure (above the 7 bar supply is allowed)
INITIAL_T = (200.0, 400.0)   # K: the bounds of T_env and T_s in the parameter table


class ScenarioSettingError(settings.SettingError, ScenarioError):
    """A scenario key or value that the schema refuses (a :class:`ScenarioError` for the callers)."""


_Table = settings.schema_base(ScenarioSettingError)


# --------------------------------------------------------------------------- [scenario], [initial]

@dataclass(frozen=True)
class Header(_Table):
    """``[scenario]``: what the run is and its time grid."""

    name: str = setting(REQUIRED, "-", None, "identifier (output file names)", "-")
    section: str = setting("", "-", None, "the paper's section it reproduces", "-")
    description: str = setting("", "-", None, "one line for reports", "-")
    duration: float = setting(60.0, "s", (0.0, DURATION_MAX), "simulated time",
                              "paper s7.2 (6 periods of 10 s, NOTES 5)", open="lo")
    dt_plant: float = setting(1e-4, "s", DT_PLANT, "fixed RK4 step of the plant", "[est] NOTES 1 (0.1 ms)")
    dt_control: float = setting(1e-3, "s", DT_CONTROL, "control period (zero-order hold); a whole number of dt_plant",
                                "[est] NOTES 1 (1 ms)")
    seed: int = setting(1, "-", (0, SEED_MAX), "seed of every random signal (random_steps, the sensors of "
                        "[sensors])",
                        "[own] explicit, so that a run is reproducible from its file")
    settle: float = setting(1.0, "s", (0.0, DURATION_MAX), "tracking errors are measured after it; below duration",
                            "paper s7.2 (Fig. 9c removes the first second)", open="hi")

    def validate(self):
        if _substeps(self.dt_control, self.dt_plant) is None:
            r = self.dt_control / self.dt_plant
            raise Invalid(f"{{0}} / {{1}} = {self.dt_control:g} / {self.dt_plant:g} = {r:g} must be a whole "
                          f"number of plant steps", "dt_control", "dt_plant")
        if not self.settle < self.duration:
            raise Invalid(f"{{0}} = {self.settle:g} s must be below {{1}} = {self.duration:g} s", "settle", "duration")


@dataclass(frozen=True)
class Initial(_Table):
    """``[initial]``: the robot at rest at (x_c, y_c), the four chambers at P and T."""

    x_c: float = setting(0.350, "m", POSITION, "end-effector x (inside the workspace)",
                         "paper s7.2 (at the reference)")
    y_c: float = setting(-0.005, "m", POSITION, "end-effector y (inside the workspace)",
                         "paper s7.2 (at the reference)")
    P: float = setting(1.0e5, "Pa", INITIAL_P, "absolute pressure, all four chambers", "NOTES 4 (atmospheric)",
                       open="lo")
    T: float = setting(298.0, "K", INITIAL_T, "temperature, all four chambers", "paper T3", open="both")


# --------------------------------------------------------------------------- [reference]

@dataclass(frozen=True)
class ConstantReference(_Table):
    """A fixed point (section 7.2)."""

    type: ClassVar[str] = "constant"
    x: float = setting(0.350, "m", POSITION, "x_cd", "paper s7.2")
    y: float = setting(-0.005, "m", POSITION, "y_cd", "paper s7.2")


@dataclass(frozen=True)
class TrackingReference(_Table):
    """Section 7.1: x_cd = x0 + vx t, y_cd = y0 + amp sin(wx x_cd)."""

    type: ClassVar[str] = "tracking"
    x0: float = setting(0.3, "m", POSITION, "x_cd at t = 0", "paper s7.1")
    vx: float = setting(0.004, "m/s", (-SPEED_MAX, SPEED_MAX), "speed along x", "paper s7.1")
    y0: float = setting(-0.03, "m", POSITION, "mean y_cd", "paper s7.1")
    amp: float = setting(0.025, "m", (0.0, 0.5), "amplitude of the sine (at most half the 1 m box)", "paper s7.1")
    wx: float = setting(500.0, "rad/m", (0.0, 1e4), "spatial frequency (1e4 rad/m: a 0.6 mm wavelength)", "paper s7.1")


@dataclass(frozen=True)
class CircleReference(_Table):
    """Section 8.1: x_cd = xc + R cos(omega t), y_cd = yc + R sin(omega t)."""

    type: ClassVar[str] = "circle"
    xc: float = setting(0.36, "m", POSITION, "centre x",
                        "paper s8.1 moved inside the workspace (scenarios/circle.toml)")
    yc: float = setting(-0.005, "m", POSITION, "centre y", "paper s8.1 moved inside the workspace")
    radius: float = setting(0.04, "m", (0.0, 0.5), "radius R", "paper s8.1")
    omega: float = setting(1.0 / 3.0, "rad/s", (-20.0, 20.0), "angular rate (the paper's 2t/6); 20 rad/s: jerk R w^3 "
                           "far beyond the valves", "paper s8.1")


KPNEU_SOURCES = ("auto", "file", "table")


@dataclass(frozen=True)
class FileReferenceTable(_Table):
    """Your own trajectory: samples from a CSV or NPZ file, smoothed and differentiated (:mod:`birthsim.trajectory`).

    K_pneud: with ``kpneu = "auto"`` (the default) the file's K_pneud1, K_pneud2 columns when
    it has them, else the ``[kpneu]`` table; ``"file"`` requires the columns, ``"table"``
    ignores them.  A ``[kpneu]`` table given together with K_pneud from the file is refused
    (two sources for one signal).
    """

    type: ClassVar[str] = "file"
    path: str = setting(REQUIRED, "-", None, "CSV (header row) or NPZ file with t (s), x_c, y_c (m) and optionally "
                        "K_pneud1, K_pneud2 (N/m); relative to the scenario file", "-")
    cutoff: float = setting(trajectory.CUTOFF_DEFAULT, "Hz", trajectory.CUTOFF_RANGE,
                            "-3 dB corner of the zero-phase smoothing (Savitzky-Golay, degree 5, on the control grid) "
                            "that also gives the three derivatives", "[own] sqrt(K_cl/M)/(2 pi) at the paper's "
                            "K_cl = 2000 N/m, M = 2 kg; bounds: birthsim.trajectory.CUTOFF_RANGE")
    kpneu: str = setting("auto", "-", None, "where K_pneud comes from: auto (the file's columns if any, else "
                         "[kpneu]), file (the file's, required), table ([kpneu], the file's ignored)", "[own]",
                         choices=KPNEU_SOURCES)
    sha256: str = setting("", "-", None, "the file's SHA-256 (64 hex digits), optional: a file with other contents "
                          "is refused, and a sweep's run ids then follow the contents", "[own]")

    def validate(self):
        if self.sha256 and not (len(self.sha256) == 64 and all(c in "0123456789abcdef" for c in self.sha256)):
            raise Invalid(f"{{0}} = {self.sha256!r} is not a SHA-256 (64 lower-case hex digits)", "sha256")

    def resolve(self, source: str) -> Path:
        """``path`` as a file: relative paths from the folder of the scenario file ``source`` (else the cwd)."""
        p = Path(self.path).expanduser()
        if p.is_absolute() or source.startswith("<"):
            return p
        return Path(source).parent / p


# --------------------------------------------------------------------------- [kpneu]

@dataclass(frozen=True)
class ConstantKpneu(_Table):
    """Constant pneumatic stiffness references (section 7.2)."""

    type: ClassVar[str] = "constant"
    K1: float = setting(6000.0, "N/m", K_PNEUD, "K_pneud1 (cylinder 1)", "paper s7.2")
    K2: float = setting(3000.0, "N/m", K_PNEUD, "K_pneud2 (cylinder 2)", "paper s7.2")


@dataclass(frozen=True)
class RandomStepsKpneu(_Table):
    """Section 7.1: random steps smoothed by tanh (C^1), seeded by ``scenario.seed``."""

    type: ClassVar[str] = "random_steps"
    K1_0: float = setting(1091.0, "N/m", K_PNEUD, "K_pneud1 before the first step", "paper s7.1")
    K2_0: float = setting(540.0, "N/m", K_PNEUD, "K_pneud2 before the first step", "paper s7.1")
    K1_range: tuple[float, ...] = setting([2000.0, 6000.0], "N/m", K_PNEUD, "[low, high] of the K_pneud1 "
                                          "levels", "[own] reachable with 1-7 bar over the path", length=2)
    K2_range: tuple[float, ...] = setting([1000.0, 3000.0], "N/m", K_PNEUD, "[low, high] of the K_pneud2 "
                                          "levels", "[own]", length=2)
    t_first: float = setting(0.5, "s", (0.0, DURATION_MAX), "time of the first step", "[own] after the start at P_atm")
    hold: float = setting(4.0, "s", (0.0, DURATION_MAX), "time between steps", "[own]", open="lo")
    tau: float = setting(0.3, "s", (0.0, SLOW_MAX), "tanh time constant of a step", "[own]", open="lo")

    def validate(self):
        for k in ("K1_range", "K2_range"):
            lo, hi = getattr(self, k)
            if not lo < hi:
                raise Invalid(f"{{0}} = [{lo:g}, {hi:g}] N/m must be [low, high] with low < high", k)


# --------------------------------------------------------------------------- [schedule]

@dataclass(frozen=True)
class ConstantSchedule(_Table):
    """Constant closed-loop stiffness and damping (checked against eq. (64) before a run)."""

    type: ClassVar[str] = "constant"
    K_clx: float = setting(1500.0, "N/m", (0.0, K_CL_MAX), "Cartesian stiffness along x", "paper s7.2 (periods 1, 4)")
    K_cly: float = setting(1500.0, "N/m", (0.0, K_CL_MAX), "Cartesian stiffness along y", "paper s7.2")
    B_cl1: float = setting(250.0, "N s/m", (0.0, B_CL_MAX), "damping, cylinder 1", "paper s7.2")
    B_cl2: float = setting(500.0, "N s/m", (0.0, B_CL_MAX), "damping, cylinder 2", "paper s7.2")
    K_clxy: float = setting(0.0, "N/m", (-K_CL_MAX, K_CL_MAX),
                            "off-diagonal Cartesian stiffness (a full symmetric K_cart; controllers with a full "
                            "Cartesian stiffness only)", "own (the paper's K_cart is diagonal)")


@dataclass(frozen=True)
class PeriodSchedule(_Table):
    """One entry per period (K_clx = K_cly = K_cl); the last entry holds after the last period.

    A single number for a list key fills every period (``--set schedule.K_cl=2500``), as in a sweep's grid.
    """

    type: ClassVar[str] = "periods"
    BROADCAST: ClassVar[tuple[str, ...]] = ("K_cl", "B_cl1", "B_cl2", "K_clxy")
    period: float = setting(10.0, "s", (0.0, DURATION_MAX), "length of a period", "paper s7.2", open="lo")
    K_cl: tuple[float, ...] = setting([1500.0, 2250.0, 3000.0, 1500.0, 2250.0, 3000.0], "N/m", (0.0, K_CL_MAX),
                                      "K_clx = K_cly per period", "paper s7.2, NOTES 5", min_length=1)
    B_cl1: tuple[float, ...] = setting([250.0] * 3 + [500.0] * 3, "N s/m", (0.0, B_CL_MAX), "B_cl1 per period",
                                       "paper s7.2, NOTES 5", min_length=1)
    B_cl2: tuple[float, ...] = setting([500.0] * 3 + [1000.0] * 3, "N s/m", (0.0, B_CL_MAX), "B_cl2 per period",
                                       "paper s7.2, NOTES 5", min_length=1)
    K_clxy: tuple[float, ...] = setting([], "N/m", (-K_CL_MAX, K_CL_MAX),
                                        "off-diagonal Cartesian stiffness per period (empty: 0)",
                                        "own (the paper's K_cart is diagonal)")

    def validate(self):
        lens = {k: len(getattr(self, k)) for k in ("K_cl", "B_cl1", "B_cl2")}
        if len(set(lens.values())) > 1:
            # the expected length: the one most of the three share (on a tie K_cl's, the stiffness per period)
            n = max(lens.values(), key=lambda m: (list(lens.values()).count(m), m == lens["K_cl"]))
            bad = next(k for k in lens if lens[k] != n)
            same = [k for k in lens if lens[k] == n]
            raise Invalid(f"{{0}} has {lens[bad]} entr{'y' if lens[bad] == 1 else 'ies'}; expected {n}, one per "
                          f"period as "
                          + " and ".join(f"{{{i + 1}}}" for i in range(len(same)))
                          + " (a single number fills every period)", bad, *same)
        if self.K_clxy and len(self.K_clxy) != len(self.K_cl):
            raise Invalid(f"{{0}} must be empty or have one entry per period: got {len(self.K_clxy)}, "
                          f"expected {len(self.K_cl)}", "K_clxy")


# --------------------------------------------------------------------------- [force]

@dataclass(frozen=True)
class NoForce(_Table):
    """No external force."""

    type: ClassVar[str] = "none"


@dataclass(frozen=True)
class PlateauForce(_Table):
    """Section 7.2 read as in NOTES 5: per period a y-only, a two-axis and an x-only plateau."""

    type: ClassVar[str] = "plateaus"
    period: float = setting(10.0, "s", (0.0, DURATION_MAX), "length of a period", "paper s7.2", open="lo")
    n_periods: int = setting(6, "-", (0, 1000), "number of periods with forces (1000 of 10 s: beyond DURATION_MAX)",
                             "paper s7.2")
    F_x: float = setting(-50.0, "N", (-F_MAX, F_MAX), "F_ex on its plateaus", "NOTES 5 (Table 4: about 50 N, F_ex < 0)")
    F_y: float = setting(50.0, "N", (-F_MAX, F_MAX), "F_ey on its plateaus", "NOTES 5 (F_ey > 0)")
    y_on: float = setting(0.5, "s", (0.0, DURATION_MAX), "F_ey ramps up, in the period", "[own] NOTES 5")
    x_on: float = setting(3.5, "s", (0.0, DURATION_MAX), "F_ex ramps up (a quarter cycle later)", "[own] NOTES 5")
    y_off: float = setting(6.5, "s", (0.0, DURATION_MAX), "F_ey ramps down", "[own] NOTES 5")
    x_off: float = setting(9.5, "s", (0.0, DURATION_MAX), "F_ex ramps down", "[own] NOTES 5")
    ramp: float = setting(0.2, "s", (0.0, SLOW_MAX), "raised-cosine ramp length", "[own]", open="lo")
    measure: float = setting(1.0, "s", (0.0, DURATION_MAX), "eq. (B.1) window, the end of each plateau", "[own]",
                             open="lo")
    rest: float = setting(0.3, "s", (0.0, DURATION_MAX), "window just before an axis's force ramps up: the "
                          "position that axis's displacement is measured from (eq. B.1 read as a displacement due "
                          "to the force); shorter where the schedule leaves less room after t = 0 or the previous "
                          "ramp", "[own]", open="lo")

    def validate(self):
        if not (0 <= self.y_on < self.x_on < self.y_off < self.x_off <= self.period):
            raise Invalid(f"the plateaus need 0 <= {{0}} < {{1}} < {{2}} < {{3}} <= {{4}}; got {self.y_on:g}, "
                          f"{self.x_on:g}, {self.y_off:g}, {self.x_off:g}, {self.period:g} s",
                          "y_on", "x_on", "y_off", "x_off", "period")
        room = min(self.x_on - self.y_on, self.y_off - self.x_on, self.x_off - self.y_off) - self.ramp
        if not self.measure <= room:
            raise Invalid(f"{{0}} = {self.measure:g} s must fit in each plateau after its ramp: at most {room:g} s",
                          "measure")


@dataclass(frozen=True)
class HandForce(_Table):
    """Section 8.2: a push by hand on x, then one on y, measured with a force sensor (Fig. 12a, 13a).

    Each push ramps up, is held and ramps down; the hand adds a band-limited noise (white noise
    through a first-order low-pass of ``noise_hz``, ``noise`` RMS as a fraction of the level,
    seeded by ``scenario.seed``) and, from grabbing the sensor, a component on the other axis of
    ``cross`` times the push (the paper's remark in s8.2).
    """

    type: ClassVar[str] = "hand"
    F_x: float = setting(40.0, "N", (-F_MAX, F_MAX), "push on x (held level)", "paper T.B6/B7 scaled to this "
                         "geometry's workspace (birthsim.table5)")
    F_y: float = setting(-30.0, "N", (-F_MAX, F_MAX), "push on y (held level)", "paper T.B6/B7 scaled (F_ey < 0)")
    x_on: float = setting(1.0, "s", (0.0, DURATION_MAX), "the x push starts ramping up", "[own]")
    y_on: float = setting(6.5, "s", (0.0, DURATION_MAX), "the y push starts ramping up", "[own]")
    ramp: float = setting(0.6, "s", (0.0, SLOW_MAX), "ramp up and down (raised cosine)", "[est] a hand's push",
                          open="lo")
    hold: float = setting(3.5, "s", (0.0, DURATION_MAX), "held between the ramps", "[est] Fig. 12a", open="lo")
    noise: float = setting(0.08, "-", (0.0, 1.0), "hand noise, RMS as a fraction of the level", "[est] Fig. 12a, 13a")
    noise_hz: float = setting(3.0, "Hz", (0.01, 100.0), "corner of the hand noise's low-pass", "[est] Fig. 12a, 13a")
    cross: float = setting(0.15, "-", (-1.0, 1.0), "component on the other axis, fraction of the push",
                           "[est] s8.2 (grabbing the sensor)")
    measure: float = setting(2.0, "s", (0.0, DURATION_MAX), "eq. (B.1) window, the end of each hold", "[own]",
                             open="lo")
    rest: float = setting(0.5, "s", (0.0, DURATION_MAX), "window before each push: the position its displacement is "
                          "measured from (eq. B.1)", "[own]", open="lo")

    def validate(self):
        if not self.measure <= self.hold:
            raise Invalid(f"{{0}} = {self.measure:g} s must fit in {{1}} = {self.hold:g} s", "measure", "hold")
        if not self.x_on + 2 * self.ramp + self.hold + self.rest <= self.y_on:
            raise Invalid(f"the x push ({{0}} = {self.x_on:g} s + 2 ramps + hold) and the rest window must end "
                          f"before {{1}} = {self.y_on:g} s", "x_on", "y_on")
        if not self.rest <= self.x_on:
            raise Invalid(f"{{0}} = {self.rest:g} s must fit before {{1}} = {self.x_on:g} s", "rest", "x_on")
# --------------------------------------------------------------------------- [load]

@dataclass(frozen=True)
class LoadCheck(_Table):
    """``[load]``: the static loads checked before a run (:func:`birthsim.feasibility.check_load`).

    Each push of the scenario's ``[force]`` (every plateau or held hand push, by its own vector:
    direction matters, a -50 N push on x and a +50 N push on y load different chambers) is held
    at the requested stiffness: the loaded pose of each controller (its own rendered stiffness,
    :mod:`birthsim.statics`) and the chamber pressures that hold it at K_pneud
    (:mod:`birthsim_models.load`) are predicted; a pressure beyond [P_atm, P_s] less ``margin``,
    (``margin`` below the supply, ``margin_atm`` above the atmosphere, shares of P_s - P_atm),
    or a loaded pose beyond a stroke end, is refused (``check = "refuse"``) or written to the
    run's warnings (``"warn"``: the run goes on, e.g. to drive a piston onto its end stop on
    purpose).  ``force_max`` > 0 adds a push of that size in every direction (LOAD_DIRECTIONS)
    at the reference of every schedule entry.
    """

    check: str = setting("refuse", "-", None, "refuse: an infeasible static load stops the run before it starts; "
                         "warn: the run goes on and the prediction goes to its warnings", "[own]",
                         choices=LOAD_CHECKS)
    force_max: float = setting(0.0, "N", (0.0, F_MAX), "a push of this size in every direction, besides the "
                               "scenario's own pushes (0: the scenario's own pushes only, by their vectors)",
                               "[own] the scenario's own largest push is its default")
    margin: float = setting(LOAD_MARGIN, "-", LOAD_MARGIN_BOUNDS, "share of P_s - P_atm kept below the supply by the "
                            "predicted chamber pressures", "[own] birthsim.scenario.LOAD_MARGIN (refuses a chamber "
                            "within 3 % of the supply)")
    margin_atm: float = setting(LOAD_MARGIN_ATM, "-", LOAD_MARGIN_BOUNDS, "share of P_s - P_atm kept above the "
                                "atmosphere by the predicted chamber pressures",
                                "[own] birthsim.scenario.LOAD_MARGIN_ATM (measured runs settle near P_atm)")

    def validate(self):
        if not self.margin + self.margin_atm < 0.9:
            raise Invalid(f"{{0}} + {{1}} = {self.margin + self.margin_atm:g} must leave a tenth of P_s - P_atm "
                          f"(below 0.9)", "margin", "margin_atm")


# --------------------------------------------------------------------------- [valves]

_DEFAULT_MAP_NOTE = "empty: the synthesized map data/valve/mpye5_m5_010b_synthetic.csv"


@dataclass(frozen=True)
class Valves(_Table):
    """``[valves]``: the valve map files (format: ``birthsim_codegen.valve_map``; docs/valve_maps.md).

    The plant's map gives its valves' flows (times ``params.valve_gain``); the controller's
    is the one its inverse map assumes: a measured plant against a nominal controller is
    ``plant = "my_rig.csv"`` alone.  Paths are relative to the scenario file.
    """

    plant: str = setting("", "-", None, f"valve map of the plant's valves; {_DEFAULT_MAP_NOTE}", "NOTES 2")
    controller: str = setting("", "-", None, f"valve map the controllers invert; {_DEFAULT_MAP_NOTE}", "NOTES 2")


# --------------------------------------------------------------------------- [sim]

INTEGRATORS = ("rk4", "imex")
# s: the largest plant step of the linearly implicit integrator at which the paper's scenarios stay
# within 0.5 % (Table 4) and 0.01 mm (tracking errors) of RK4 at 0.1 ms (tests/test_imex.py, docs/integrators.md)
IMEX_STEP_MAX = 1e-3
# -: the cap on h lambda of the friction mode of the imex step (checked before the run along the reference, and
# in the C driver along the run at the plant's pose): models/layout.py, where its measurement is given
IMEX_FRICTION_H_LAMBDA_MAX = _layout.IMEX_FRICTION_H_LAMBDA_MAX


@dataclass(frozen=True)
class Limits(_Table):
    """``[limits]``: when a piston counts as on an end stop, and when a run is reported for it (issue 23).

    A piston is at an end stop while the plant's position is within ``stop_margin`` of a stroke
    end (+/- l_i/2): on the penalty stop itself, or held just short of it by the air of the
    dead volume (a cushion, 0.2 mm short in the fast figure eight).  The time at each stop and
    the time each valve saturates go into ``summary.json`` (``limits``), the tables and the sweep
    rows; a run at a stop longer than ``stop_share_max`` of its time is reported beside its
    status (``end_stop``), and a disturbance plateau with contact is marked and not a valid
    stiffness (:func:`birthsim.metrics.limits`, :func:`birthsim.metrics.stiffness`); so is one
    during which a valve saturated (:func:`birthsim.metrics.valve_saturated`, the run's
    ``t_sat_*`` test) for more than ``sat_share_max`` of its measurement window.  A run without
    external force whose rms error after ``scenario.settle`` exceeds ``track_rms_max`` on x or y is
    reported likewise (``track_report``, :func:`birthsim.metrics.track_report`): it finished, but
    does not follow its reference.
    """

    stop_margin: float = setting(1e-3, "m", (0.0, 0.02), "a piston within this of a stroke end is at the end stop "
                                 "(= the controllers' ctl_aw_stop_margin by default)", "[own] the last millimetre")
    stop_share_max: float = setting(0.02, "-", (0.0, 1.0), "a run at an end stop for more than this share of its "
                                    "time is reported as such beside its status", "[own] a 1 s contact in 60 s "
                                    "is reported")
    sat_share_max: float = setting(0.05, "-", (0.0, 1.0), "a disturbance plateau during which a valve saturated "
                                   "for more than this share of its eq. (B.1) window is marked (S) and is not a "
                                   "valid stiffness", "[own] 50 ms of the 1 s window of 7.2: a loop that keeps "
                                   "clipping a valve, not a single clipped request")
    track_rms_max: float = setting(0.01, "m", (0.0, 1.0), "a run without external force whose rms Cartesian error "
                                   "(x or y, after scenario.settle) is above this is reported beside its status as "
                                   "not tracking", "[own] ten times the paper's tracking rms of about 1 mm (Fig. 8)")


@dataclass(frozen=True)
class Sim(_Table):
    """``[sim]``: the plant's integrator (docs/integrators.md).

    ``rk4`` (the default, every published number) steps the plant by classical RK4 at
    ``scenario.dt_plant``; ``imex`` by the linearly implicit ``plant_step_imex`` (ROS34PW2,
    implicit in the mechanics, explicit in the chambers) at ``imex_step``, one step per
    1 ms control period by default.
    """

    integrator: str = setting("rk4", "-", None, "rk4: classical RK4 at scenario.dt_plant; imex: the linearly implicit "
                              "step (models/plant.py imex_step) at sim.imex_step", "[own] docs/integrators.md",
                              choices=INTEGRATORS)
    imex_step: float = setting(1e-3, "s", (DT_PLANT[0], IMEX_STEP_MAX), "plant step of the imex integrator; a whole "
                               "number per scenario.dt_control", "tests/test_imex.py (accepted up to 1 ms)")


# --------------------------------------------------------------------------- the scenario

def _header_entry(key: str) -> property:
    """A read-only attribute of a :class:`Scenario`: ``key`` of its ``[scenario]`` table."""
    return property(operator.attrgetter(f"scenario.{key}"), doc=f"``scenario.{key}``")


@dataclass(frozen=True)
class Scenario(_Table):
    """A validated scenario: one attribute per table (``sc.reference.type``, ``sc.force.F_x``).

    ``source`` is where it was read from; ``tables`` the tables as read, after the overrides
    (the input of a sweep's run id).
    """

    SHORTHAND: ClassVar[str] = "scenario"

    scenario: Header = table(Header, "what the run is and its time grid")
    initial: Initial = table(Initial, "the initial state")
    reference: ConstantReference | TrackingReference | CircleReference | FileReferenceTable = variant(
        {"constant": ConstantReference, "tracking": TrackingReference, "circle": CircleReference,
         "file": FileReferenceTable}, "constant", "the Cartesian reference", "paper s7.1, s7.2, s8.1; file: own")
    kpneu: ConstantKpneu | RandomStepsKpneu = variant(
        {"constant": ConstantKpneu, "random_steps": RandomStepsKpneu}, "constant", "pneumatic stiffness references",
        "paper s7.1, s7.2")
    schedule: ConstantSchedule | PeriodSchedule = variant(
        {"constant": ConstantSchedule, "periods": PeriodSchedule}, "constant", "closed-loop stiffness and damping",
        "paper s7")
    force: NoForce | PlateauForce | HandForce = variant(
        {"none": NoForce, "plateaus": PlateauForce, "hand": HandForce}, "none", "the end-effector force",
        "paper s7.2, s8.2, NOTES 5")
    load: LoadCheck = table(LoadCheck, "the static loads checked before a run: chamber pressures and strokes",
                            "[own] issue 23 item 4")
    sensors: Sensors = table(Sensors, "what the controller sees: the exact state, or the rig's sensors and "
                             "estimator", "NOTES 3")
    valves: Valves = table(Valves, "the valve maps of the plant and of the controller", "NOTES 2")
    sim: Sim = table(Sim, "the plant's integrator", "docs/integrators.md")
    limits: Limits = table(Limits, "end stops: when a piston is on one, when a run is reported for it", "issue 23")
    params: Mapping[str, float] = param_table(_params.PARAMS, "plant parameter overrides", "birthsim_models.params")
    ctl_params: Mapping[str, float] = param_table(_params.PARAMS, "controller parameter overrides",
                                                  "birthsim_models.params")
    source: str = settings.meta("<dict>")
    tables: dict = settings.meta(None)
    samples: object = settings.meta(None)      # a trajectory.FileReference given in Python (with_samples)

    def validate(self):
        if self.reference.type == "file" and self.reference.kpneu == "file" and "kpneu" in (self.tables or {}):
            raise Invalid("{0} = 'file' takes K_pneud from the reference file: a [kpneu] table as well is refused "
                          "(remove it, or set {0} = 'table')", "reference.kpneu")
        for name in ("params", "ctl_params"):     # relations between parameters (S_n < S_p, ...)
            try:
                _params.pack(getattr(self, name))
            except _params.ParameterError as exc:
                raise Invalid("{0}: " + str(exc).replace("{", "{{").replace("}", "}}"), name) from None
        if self.sim.integrator == "imex":
            if _substeps(self.dt_control, self.sim.imex_step) is None:
                r = self.dt_control / self.sim.imex_step
                raise Invalid(f"{{0}} / {{1}} = {self.dt_control:g} / {self.sim.imex_step:g} = {r:g} must be a whole "
                              f"number of plant steps", "scenario.dt_control", "sim.imex_step")
            if self.sensors.mode != "ideal":
                raise Invalid(f"{{0}} = 'imex' is refused with {{1}} = {self.sensors.mode!r}: the rig's sensing "
                              f"advances the plant by RK4 at scenario.dt_plant (set {{0}} = 'rk4')",
                              "sim.integrator", "sensors.mode")
            lugre = float(_params.pack(self.params)[_params.INDEX["friction_lugre"]])
            if lugre > 0.5:
                raise Invalid(f"{{0}} = 'imex' is refused with {{1}} = {lugre:g} (LuGre): its stick-slip runs move "
                              f"by 0.05 mm between the integrators, above the 0.01 mm it is accepted for "
                              f"(docs/integrators.md; set {{0}} = 'rk4')", "sim.integrator", "params.friction_lugre")
        for key in ("plant", "controller"):      # read and check the maps now (cached)
            try:
                self.valve_map(key)
            except valve_mod.ValveMapError as exc:
                raise Invalid("{0}: " + str(exc).replace("{", "{{").replace("}", "}}"), f"valves.{key}") from None

    @property
    def folder(self) -> Path | None:
        """The scenario file's folder (relative paths start there); None for a scenario not read from a file."""
        return Path(self.source).parent if self.source and not self.source.startswith("<") else None

    def valve_map(self, which: str) -> "valve_mod.ValveMap":
        """The valve map of ``"plant"`` or ``"controller"`` (``[valves]``), checked."""
        return valve_mod.load(getattr(self.valves, which), self.folder)

    # the scenario table's entries, used everywhere
    name = _header_entry("name")
    seed = _header_entry("seed")
    settle = _header_entry("settle")
    duration = _header_entry("duration")
    dt_control = _header_entry("dt_control")
    dt_plant = _header_entry("dt_plant")

    @property
    def n_sub(self) -> int:
        """RK4 steps per control period (``scenario.dt_plant``); :attr:`plant_grid` is the chosen integrator's."""
        return plant_substeps(self.dt_control, self.dt_plant)

    @property
    def plant_grid(self) -> tuple[str, float, int]:
        """``(integrator, step, steps per control period)`` of the plant (``[sim]``)."""
        if self.sim.integrator == "imex":
            return "imex", float(self.sim.imex_step), plant_substeps(self.dt_control, self.sim.imex_step)
        return "rk4", float(self.dt_plant), self.n_sub

    @property
    def n_periods(self) -> int:
        return int(round(self.duration / self.dt_control))

    def p_plant(self) -> np.ndarray:
        return _params.pack(self.params)

    def p_ctl(self) -> np.ndarray:
        return _params.pack(self.ctl_params)


def with_samples(sc: Scenario, samples) -> Scenario:
    """``sc`` (a ``reference.type = "file"`` scenario) following the in-memory samples ``samples``
    (a :class:`birthsim.trajectory.FileReference`) instead of reading ``reference.path``."""
    import dataclasses
    if sc.reference.type != "file":
        raise ScenarioSettingError(f"{sc.source}: reference.type = {sc.reference.type!r}: samples go with "
                                   f"reference.type = 'file'")
    return dataclasses.replace(sc, samples=samples)


def _substeps(dt_control: float, dt_plant: float) -> int | None:
    """dt_control / dt_plant if it is a whole number >= 1 (to 1e-9 relative), else None."""
    if not (dt_plant > 0 and dt_control > 0):
        return None
    ratio = dt_control / dt_plant
    n = int(round(ratio))
    return n if n >= 1 and abs(ratio - n) <= 1e-9 * max(ratio, 1) else None


def plant_substeps(dt_control: float, dt_plant: float) -> int:
    """The number of plant steps per control period; refuses a non-integer ratio."""
    n = _substeps(dt_control, dt_plant)
    if n is None:
        raise ScenarioError(f"dt_control / dt_plant = {dt_control:g} / {dt_plant:g} s must be a whole number "
                            f"of plant steps (both positive)")
    return n


def describe() -> list[settings.Entry]:
    """Every key of a scenario file (unit, default, bounds, doc, source): for generated docs."""
    return settings.describe(Scenario)


def validate(tables: Mapping, source: str = "<dict>", sets=(), origin: str = "--set",
             origins: Mapping[str, str] | None = None) -> Scenario:
    """The Scenario of ``tables`` (a parsed file) with the ``key=value`` overrides ``sets`` (from ``origin``)."""
    merged, origins = settings.merge(Scenario, tables, list(sets), origin, origins)
    return settings.parse(Scenario, merged, source, origins, {"source": source, "tables": merged})


def find(name_or_path: str | Path) -> Path:
    """A scenario file: by name (``scenarios/NAME.toml``) or path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = SCENARIO_DIR / f"{name_or_path}.toml"
    if not path.exists():
        known = sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))
        raise ScenarioSettingError(f"scenario {str(name_or_path)!r} not found; known: {', '.join(known)}")
    return path


def read(name_or_path: str | Path) -> tuple[dict, str]:
    """``(tables, source)`` of a scenario file, unchecked (see :func:`validate`)."""
    path = find(name_or_path)
    tables, _ = inputs.read_toml(path, inputs.SCENARIO_MAX, ScenarioSettingError)   # a regular file, capped, text
    return tables, str(path)


def load(name_or_path: str | Path, sets: list[str] | None = None) -> Scenario:
    """A scenario by name (``scenarios/NAME.toml``) or path, with ``--set`` overrides."""
    tables, source = read(name_or_path)
    return validate(tables, source, sets or [])



if __name__ == "__main__":       # python -m birthsim.scenario --doc > docs/scenarios.md
    import sys

    from birthsim.scenario_doc import main as _doc_main
    sys.exit(_doc_main())
