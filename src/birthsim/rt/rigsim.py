"""The simulated rig: the generated plant, the valve spool lag, the sensors, external forces.

One :class:`SimulatedRig` is what the hardware is to the loop: it takes four valve
set-points, is advanced by whole rig ticks, and is read through sensor models (NOTES 3).
The valves, the plant and the sensors run in C, the same implementation as the simulator's
rig sensing (``generated/birthsim_sense.c``, :mod:`birthsim.sensing`), one foreign call
(``birthsim_rig_tick``) per advance:

- **valve spool lag** (NOTES 1, ``tau_valve`` of the parameter table): first order per
  valve, solved exactly over each advance; the plant receives the *mean* of the spool
  response over the interval (voltages are held within one advance);
- **pressure chain** (:class:`~birthsim.sensing.PressureSensor`): gauge line with, per
  sensor drawn once, a null offset within +/- ``accuracy`` of the span, a span error, a
  nonlinearity and a hysteresis, white noise, clipping at the output's saturation
  levels, ADC quantization, read at the end of each advance;
- **tracker** (:class:`~birthsim.sensing.Tracker`): the end-effector pose sampled at
  ``rate_hz`` (on the first rig tick at or after each sampling instant), plus its
  static-accuracy error (a smooth field of the position, ``accuracy_rms``), plus white
  noise of ``noise_rms`` per axis (the resolution), made available ``latency`` seconds
  later; each sample carries its age;
- **external force** (:class:`ForceSchedule`) at the end effector, held over an advance
  at its mid-interval value.

Every random draw comes from the C state's generator, seeded by ``RigConfig.seed``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from birthsim_models import params as _params
from birthsim_models import layout as L

from .. import sensing
from .config import RigConfig, check_rig



class ForceError(ValueError):
    pass


def _smoothstep(s):
    """C2 ramp 0 -> 1 on s in [0, 1] (quintic)."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


@dataclass
class ForceSchedule:
    """(F_ex, F_ey)(t) at the end effector (N): sums of smoothed steps.

    ``steps_x``, ``steps_y``: lists of (t_i, dF_i), each a change of ``dF_i`` newtons
    ramped over ``ramp`` seconds from ``t_i``.  Build from a spec (:meth:`parse`):

    - ``none``
    - ``const:FX,FY``                      constant from t = 0 (ramped)
    - ``steps:T=FX,FY;T=FX,FY;...``        piecewise constant levels from each T
    - ``plateaus:F=50,period=4,n=6,start=1[,Fx=..,Fy=..]``  the disturbance scenario 7.2
      (NOTES 5): per period P, F_ey = +Fy on [0, P/2), F_ex = -Fx on [P/4, 3P/4), so
      each period holds a y-only, a both and an x-only plateau, then rest
    - ``const`` and ``plateaus`` take ``,ramp=S`` and ``steps`` takes ``;ramp=S``
      (default 0.05 s)
    """

    steps_x: list
    steps_y: list
    ramp: float = 0.05
    spec: str = "none"

    def __call__(self, t: float) -> tuple[float, float]:
        fx = sum(dF * _smoothstep((t - ti) / self.ramp) for ti, dF in self.steps_x)
        fy = sum(dF * _smoothstep((t - ti) / self.ramp) for ti, dF in self.steps_y)
        return fx, fy

    @classmethod
    def parse(cls, spec: str) -> "ForceSchedule":
        spec = (spec or "none").strip()
        kind, _, rest = spec.partition(":")
        ramp = 0.05
        try:
            if kind == "none":
                return cls([], [], ramp, spec)
            if kind == "const":
                parts, ramp = _pop_ramp(rest.split(","), ramp)
                fx, fy = (float(v) for v in parts)
                return cls([(0.0, fx)], [(0.0, fy)], ramp, spec)
            if kind == "steps":
                items, ramp = _pop_ramp(rest.split(";"), ramp)
                levels = []
                for it in items:
                    t, _, f = it.partition("=")
                    fx, fy = (float(v) for v in f.split(","))
                    levels.append((float(t), fx, fy))
                levels.sort()
                sx, sy, px, py = [], [], 0.0, 0.0
                for t, fx, fy in levels:
                    sx.append((t, fx - px))
                    sy.append((t, fy - py))
                    px, py = fx, fy
                return cls(sx, sy, ramp, spec)
            if kind == "plateaus":
                kv = dict(item.split("=", 1) for item in rest.split(",") if item)
                known = {"F", "Fx", "Fy", "period", "n", "start", "ramp"}
                if set(kv) - known:
                    raise ForceError(f"unknown keys {sorted(set(kv) - known)} (known: {sorted(known)})")
                F = float(kv.get("F", 50.0))
                Fx, Fy = float(kv.get("Fx", F)), float(kv.get("Fy", F))
                P, n, t0 = float(kv.get("period", 4.0)), int(kv.get("n", 6)), float(kv.get("start", 1.0))
                ramp = float(kv.get("ramp", ramp))
                if not (ramp > 0 and math.isfinite(ramp)):
                    raise ForceError(f"ramp = {ramp!r} s must be positive")
                if not (P > 0 and math.isfinite(P)) or n < 1:
                    raise ForceError(f"period = {P!r} s must be positive and n = {n!r} at least 1")
                if not all(math.isfinite(v) for v in (Fx, Fy, t0)):
                    raise ForceError(f"F, Fx, Fy, start must be finite (got {Fx!r}, {Fy!r}, {t0!r})")
                sx, sy = [], []
                for i in range(n):
                    a = t0 + i * P
                    sy += [(a, +Fy), (a + P / 2, -Fy)]
                    sx += [(a + P / 4, -Fx), (a + 3 * P / 4, +Fx)]
                return cls(sx, sy, ramp, spec)
        except (ValueError, TypeError) as exc:
            raise ForceError(f"force schedule {spec!r}: {exc}") from None
        raise ForceError(f"force schedule {spec!r}: kind must be none, const, steps or plateaus")


def _pop_ramp(parts, ramp):
    out = []
    for p in parts:
        p = p.strip()
        if p.startswith("ramp="):
            ramp = float(p[5:])
        elif p:
            out.append(p)
    if not (ramp > 0 and math.isfinite(ramp)):
        raise ValueError(f"ramp = {ramp!r} s must be positive")
    return out, ramp


class SimulatedRig:
    """Plant + spool lag + sensors + forces, advanced by whole rig ticks.

    ``p`` is the plant's parameter vector (:mod:`birthsim_models.params`), ``valve_map`` the
    plant's valve map (:class:`birthsim.valve_maps.ValveMap`; None: the synthesized map).  The spool, the
    sensors and the plant run in C (:class:`birthsim.sensing.RigSensors`, the same code the
    simulator's rig sensing runs): one foreign call per advance.
    """

    def __init__(self, lib, cfg: RigConfig, forces: ForceSchedule | None = None, p=None, valve_map=None):
        check_rig(cfg)
        self.lib = lib
        self.cfg = cfg
        self.p = np.ascontiguousarray(_params.defaults() if p is None else _params.validate(p))
        self.P_atm = float(self.p[_params.INDEX["P_atm"]])
        self.l = (float(self.p[_params.INDEX["l1"]]), float(self.p[_params.INDEX["l2"]]))
        self.forces = forces or ForceSchedule.parse("none")
        if lib.driver is None:
            raise RuntimeError("the rig needs the compiled library (birthsim.load()), not the CasADi path")
        q0 = np.asarray(lib.ikm(pos=[cfg.x0, cfg.y0], p=self.p), float)
        self.x = np.zeros(L.STATE.size)
        self.x[L.STATE["q"]] = q0
        self.x[L.STATE["P"]] = cfg.p0
        self.x[L.STATE["T"]] = cfg.T0
        # buffers handed to C, allocated once and checked once
        self.sensors = sensing.RigSensors(lib, sensing.pack(cfg.pressure, cfg.tracker, sensing.EstimatorSettings()),
                                          cfg.seed, self.p, self.x, valve_map=valve_map)
        self.t = 0.0
        self.ticks = 0
        self.diverged = False
        self.F = np.zeros(2)
        self.true_pose = np.asarray(lib.fkm(q=self.x[L.STATE["q"]], p=self.p), float)

    @property
    def spool(self) -> np.ndarray:
        """The voltages the plant saw over the last advance: the spools' mean response (V)."""
        return self.sensors.U_applied.copy()

    def advance(self, U, n_ticks: int = 1) -> bool:
        """Apply set-points ``U`` (4, V) for ``n_ticks`` rig ticks; False if the plant diverged."""
        dt = n_ticks * self.cfg.period
        s = self.sensors
        s.U[:] = U
        s.fext[:] = self.forces(self.t + 0.5 * dt)
        self.F[:] = s.fext
        rc = s.tick(n_ticks * self.cfg.n_sub, self.cfg.plant_step)
        self.t += dt
        self.ticks += n_ticks
        if rc != 0:
            # C kept the last physical state: the rig reports the divergence and goes safe
            self.diverged = True
            return False
        return True

    def pressure_volts(self) -> np.ndarray:
        """The pressure sensors' outputs read at the end of the last advance (V)."""
        return self.sensors.volts.copy()

    def sense(self):
        """(pressure volts (4), pose (2), tracker sample age (s), tracker sample counter)."""
        s = self.sensors
        return s.volts.copy(), s.pose.copy(), s.age, s.seq

    def true_cartesian(self) -> np.ndarray:
        self.true_pose = np.asarray(self.lib.fkm(q=self.x[L.STATE["q"]], p=self.p), float)
        return self.true_pose
