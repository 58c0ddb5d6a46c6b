"""State estimation for the controller: what ``meas`` = (y1, y2, v1, v2, P_p1, P_n1, P_p2, P_n2) needs.

The rig measures four chamber pressures at the control rate and the end-effector pose at
the tracker's rate (80-250 Hz, with noise and latency, NOTES 3).  From them:

- **piston positions** y = IKM(pose) (eq. 4, 10; ``lib.ikm``) for each new tracker sample;
- **positions and velocities at the control rate** by an alpha-beta tracker per joint
  (a steady-state Kalman-type filter for a constant-velocity model), with gains from a
  *bandwidth*: both poles of the discrete error dynamics at z = r = exp(-w dt), w = 2 pi
  ``bandwidth_hz``, dt the interval between tracker samples::

      predict to the sample's time:  y- = y + v (t_m - t);   e = y_meas - y-
      correct:                       y = y- + alpha e,  v = v + (beta / dt) e
      alpha = 1 - r^2,  beta = (1 - r)^2      (characteristic z^2 - (2 - alpha - beta) z + (1 - alpha) = (z - r)^2)

  The sample's measurement time t_m = arrival time - its age (the tracker latency is
  carried by the protocol), so the latency is compensated by extrapolating at the
  estimated velocity to the current tick.  Equivalent continuous observer: a double pole
  at s = -w; the velocity estimate is the derivative seen through a critically damped
  second-order low-pass of corner w.  Default 12 Hz (config ``est_bandwidth_hz``): above
  the closed-loop motion of the robot (a few Hz, section 7) and low enough that the
  tracker's noise, differentiated, stays a few cm/s;
- **pneumatic force and stiffness** F_pneu = ``lib.f_pneu(P)`` (eq. 8) and
  K_pneu = ``lib.k_pneu(q, P)`` (eq. 15) from the pressures and the estimated positions,
  for monitoring and the log (the controller computes its own from ``meas``).
"""
from __future__ import annotations

import math

import numpy as np

from birthsim_models import layout as L


class AlphaBeta:
    """Position/velocity tracker of an n-vector from sporadic, delayed position samples."""

    DT_MIN = 1e-4      # s, shortest sample interval used in the gains (guards a duplicate)
    DT_MAX = 0.1       # s, longest (after a gap the filter re-initialises instead)

    def __init__(self, n: int, bandwidth_hz: float, v_max: float):
        self.n = n
        self.w = 2.0 * math.pi * float(bandwidth_hz)
        self.v_max = float(v_max)
        self.y = np.zeros(n)
        self.v = np.zeros(n)
        self.t = None          # time of the state (s, loop clock)
        self.t_last_sample = None

    @property
    def initialised(self) -> bool:
        return self.t is not None

    def reset(self, y, t) -> None:
        self.y = np.array(y, float)
        self.v = np.zeros(self.n)
        self.t = float(t)
        self.t_last_sample = float(t)

    def gains(self, dt: float) -> tuple[float, float]:
        r = math.exp(-self.w * dt)
        return 1.0 - r * r, (1.0 - r) ** 2

    def update(self, y_meas, t_meas) -> None:
        """Fuse a position sample taken at ``t_meas`` (loop clock)."""
        if self.t is None or t_meas - self.t_last_sample > self.DT_MAX:
            self.reset(y_meas, t_meas)
            return
        dt = max(t_meas - self.t_last_sample, self.DT_MIN)
        alpha, beta = self.gains(dt)
        y_pred = self.y + self.v * (t_meas - self.t)
        e = np.asarray(y_meas, float) - y_pred
        self.y = y_pred + alpha * e
        self.v = np.clip(self.v + (beta / dt) * e, -self.v_max, self.v_max)
        self.t = t_meas
        self.t_last_sample = t_meas

    def at(self, t) -> tuple[np.ndarray, np.ndarray]:
        """(position, velocity) extrapolated to ``t``."""
        return self.y + self.v * (t - self.t), self.v.copy()


class Estimator:
    """Tracker pose + pressures -> ``meas`` for the controller, and F_pneu, K_pneu."""

    def __init__(self, lib, p, bandwidth_hz: float, v_max: float, k_pneu: str = "k_pneu"):
        self.lib = lib
        self.p = p
        self._k_pneu = getattr(lib, k_pneu)      # the stiffness the controller tracks (its table entry)
        self.ab = AlphaBeta(2, bandwidth_hz, v_max)
        self.tracker_seq = None
        self.y_meas = np.full(2, np.nan)        # IKM of the latest tracker sample
        self.meas = np.full(L.MEAS.size, np.nan)
        self.F_pneu = np.full(2, np.nan)
        self.K_pneu = np.full(2, np.nan)

    def tracker_sample(self, pose, t_meas, seq) -> np.ndarray:
        """A new tracker sample (if ``seq`` is new): IKM and the alpha-beta update; returns y."""
        if seq == self.tracker_seq:
            return self.y_meas
        self.tracker_seq = seq
        q = np.asarray(self.lib.ikm(pos=pose, p=self.p), float)
        self.y_meas = q
        if np.all(np.isfinite(q)):
            self.ab.update(q, t_meas)
        return q

    def estimate(self, t, P) -> np.ndarray:
        """``meas`` at time ``t`` (8,), F_pneu and K_pneu updated; NaN until initialised."""
        if not self.ab.initialised:
            self.meas[:] = np.nan
            return self.meas
        y, v = self.ab.at(t)
        self.meas[L.MEAS["q"]] = y
        self.meas[L.MEAS["qdot"]] = v
        self.meas[L.MEAS["P"]] = P
        self.F_pneu = np.asarray(self.lib.f_pneu(P=P, p=self.p).F_pneu, float)
        self.K_pneu = np.asarray(self._k_pneu(q=y, P=P, p=self.p), float)
        return self.meas
