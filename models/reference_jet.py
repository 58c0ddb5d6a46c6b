"""Joint references from Cartesian ones: y_d and its three time derivatives (section 5).

The backstepping laws need y_di, v_di, a_di, j_di (eq. 22).  Given the Cartesian
reference and its first three derivatives, they follow from the IKM (eq. 4) by the
chain rule, applied symbolically here (no finite differences).
"""
from __future__ import annotations

import casadi as ca

from . import kinematics as kin
from ._sym import ParamView


def joint_jet(pos_jet, P: ParamView):
    """pos_jet (2x4) = [pos, dpos, ddpos, dddpos] -> (q, qdot, qddot, qdddot) each 2x1."""
    p0, p1, p2, p3 = (pos_jet[:, i] for i in range(4))
    z = ca.vertcat(p0, p1, p2)
    zdot = ca.vertcat(p1, p2, p3)
    D = lambda e: ca.jtimes(e, z, zdot)          # total time derivative along the jet
    q0 = kin.ikm(p0, P)
    q1 = D(q0)
    q2 = D(q1)
    q3 = D(q2)
    return q0, q1, q2, q3
