"""Cartesian and pneumatic-stiffness references that the backstepping laws can follow.

The laws need y_d and three derivatives (eq. 22: y_d is C^3) and K_pneud with its rate.
A change of reference is therefore a *move*: the C^3 septic smoothstep

    s(u) = 35 u^4 - 84 u^5 + 70 u^6 - 20 u^7,    u = (t - t0) / T in [0, 1]

(zero velocity, acceleration and jerk at both ends) from the current values to the new
ones, for the Cartesian position and the two K_pneud alike.  The Cartesian jet is mapped
to the joint references by ``lib.joint_reference`` (the IKM and its derivatives).
"""
from __future__ import annotations

import numpy as np


def septic(u: float) -> tuple[float, float, float, float]:
    """s, ds/du, d2s/du2, d3s/du3 of the C^3 smoothstep, clamped to [0, 1]."""
    if u <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    if u >= 1.0:
        return 1.0, 0.0, 0.0, 0.0
    u2, u3 = u * u, u * u * u
    s = u2 * u2 * (35.0 - 84.0 * u + 70.0 * u2 - 20.0 * u3)
    d1 = u3 * (140.0 - 420.0 * u + 420.0 * u2 - 140.0 * u3)
    d2 = u2 * (420.0 - 1680.0 * u + 2100.0 * u2 - 840.0 * u3)
    d3 = u * (840.0 - 5040.0 * u + 8400.0 * u2 - 4200.0 * u3)
    return s, d1, d2, d3


class Reference:
    """Current target (x_cd, y_cd, K_pneud1, K_pneud2) and the move towards it."""

    def __init__(self, pos, K_pneud):
        self.pos0 = np.array(pos, float)
        self.pos1 = self.pos0.copy()
        self.K0 = np.array(K_pneud, float)
        self.K1 = self.K0.copy()
        self.t0 = 0.0
        self.T = 0.0

    @property
    def target(self):
        return self.pos1.copy(), self.K1.copy()

    def moving(self, t: float) -> bool:
        return self.T > 0 and t < self.t0 + self.T

    def move(self, pos_from, K_from, pos_to, K_to, t0: float, T: float) -> None:
        self.pos0, self.pos1 = np.array(pos_from, float), np.array(pos_to, float)
        self.K0, self.K1 = np.array(K_from, float), np.array(K_to, float)
        self.t0, self.T = float(t0), float(T)

    def path(self, t: float, n: int = 11):
        """Sample Cartesian points of the rest of the move (for feasibility checks)."""
        if not self.moving(t):
            return [self.pos1.copy()]
        return [self.pos0 + (self.pos1 - self.pos0) * septic(u)[0]
                for u in np.linspace((t - self.t0) / self.T, 1.0, n)]

    def at(self, t: float):
        """(pos_jet 2x4 [pos, vel, acc, jerk], K_pneud (2), dK_pneud (2))."""
        jet = np.zeros((2, 4))
        if self.T > 0:
            s, d1, d2, d3 = septic((t - self.t0) / self.T)
            dpos, dK = self.pos1 - self.pos0, self.K1 - self.K0
            jet[:, 0] = self.pos0 + dpos * s
            jet[:, 1] = dpos * d1 / self.T
            jet[:, 2] = dpos * d2 / self.T ** 2
            jet[:, 3] = dpos * d3 / self.T ** 3
            return jet, self.K0 + dK * s, dK * d1 / self.T
        jet[:, 0] = self.pos1
        return jet, self.K1.copy(), np.zeros(2)
