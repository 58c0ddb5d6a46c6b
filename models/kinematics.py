"""Kinematics of the BirthSIM 2-DOF closed chain (paper section 3.1).

Closed chain (Table 2, Fig. 3): link 1 turns about O0 by the passive angle theta1 and
carries cylinder 2 (horizontal, length r2 = y2 + k2) whose rod end O2 is the end
effector; cylinder 1 (vertical, length r4 = y1 + k1) closes the triangle (d3, d6, r4),
so theta1 is a function of r4 alone (eq. 2)::

    O2 = r2 * ( sin(theta1), -cos(theta1) )          in R0, gravity along -y
    theta1 = gamma3 - asin((r4^2 - d3^2 - d6^2) / (2 d3 d6))

Joint coordinates ``q = (y1, y2)`` are the piston positions of eq. (10):
``r4 = y1 + k1``, ``r2 = y2 + k2``, ``y_i in [-l_i/2, l_i/2]``.  Cartesian position
``pos = (x_c, y_c)`` of O2 in R0 (m); gravity acts along -y.

Algebraic form.  The plant's and the controllers' expressions never evaluate an angle:
with theta1 - gamma3 = -asin(s1) (eq. 2), cos(theta1 - gamma3) = sqrt(1 - s1^2) is eq.
(7)'s square root and sin(theta1 - gamma3) = -s1, so sin theta1 and cos theta1 follow
from the angle-sum identities with the constants sin gamma3, cos gamma3
(:func:`theta1_sin_cos`).  The same numbers as through asin, sin and cos to rounding (relative
1e-15 over the workspace: ``tests/test_fast_paths.py``), and every derivative CasADi takes
of them is algebraic too.  :func:`passive_joints` keeps the angles of eq. (2) (its
output is the angles), :func:`ikm` eq. (4)'s atan2.
"""
from __future__ import annotations

import casadi as ca

from ._sym import ParamView


def lengths(q, P: ParamView):
    """r4, r2 from the piston positions (eq. 10)."""
    return q[0] + P.k1, q[1] + P.k2


def arcsin_args(q, P: ParamView):
    """The three arcsin arguments of eq. (2): (s1, s3, s5) for theta1, theta3, theta5.

    Written with the shared factors (the same quotients): s1 = (r4^2 - d3^2 - d6^2) / (2 d3 d6)
    with the constant 1 / (2 d3 d6); s3 = (r4^2 + d3^2 - d6^2) / (2 r4 d3) and
    s5 = (r4^2 + d6^2 - d3^2) / (2 r4 d6) with the one reciprocal 1 / (2 r4).
    """
    r4, _ = lengths(q, P)
    d3, d6 = P.d3, P.d6
    r4sq, d3sq, d6sq = r4**2, d3**2, d6**2
    s1 = (r4sq - d3sq - d6sq) * (1 / (2 * d3 * d6))
    inv_2r4 = 1 / (2 * r4)
    s3 = (r4sq + d3sq - d6sq) * inv_2r4 / d3
    s5 = (r4sq + d6sq - d3sq) * inv_2r4 / d6
    return s1, s3, s5


class Gamma3Given(ParamView):
    """A :class:`ParamView` that also holds (sin gamma3, cos gamma3) as given expressions (symbols
    of a function's input), so that a caller evaluates the two once for many evaluations (the
    plant step computes them once for its four RK4 stages: ``codegen/registry.py``)."""

    def __init__(self, p, sin_cos):
        super().__init__(p)
        self._gamma3_sin_cos = tuple(sin_cos)


def gamma3_sin_cos(P: ParamView):
    """sin gamma3, cos gamma3: the constants of the angle-sum identities of :func:`theta1_sin_cos`
    (the given ones of a :class:`Gamma3Given`)."""
    given = getattr(P, "_gamma3_sin_cos", None)
    if given is not None:
        return given
    return ca.sin(P.gamma3), ca.cos(P.gamma3)


def theta1_sin_cos(q, P: ParamView):
    """sin theta1 and cos theta1 of eq. (2) without an angle.

    theta1 = gamma3 + (theta1 - gamma3) with sin(theta1 - gamma3) = -s1 (eq. 2) and
    cos(theta1 - gamma3) = c1 = sqrt(1 - s1^2) (eq. 7, c1 >= 0 since asin is in
    [-pi/2, pi/2]); the angle-sum identities give

        sin theta1 = c1 sin gamma3 - s1 cos gamma3,
        cos theta1 = c1 cos gamma3 + s1 sin gamma3.
    """
    s1, _, _ = arcsin_args(q, P)
    c1, _ = cos_terms(q, P)
    sg, cg = gamma3_sin_cos(P)
    return c1 * sg - s1 * cg, c1 * cg + s1 * sg


def passive_joints(q, P: ParamView):
    """theta1, theta3, theta5 as functions of the active joints (eq. 2)."""
    s1, s3, s5 = arcsin_args(q, P)
    theta1 = P.gamma3 - ca.asin(s1)
    theta3 = -ca.asin(s3)
    theta5 = ca.asin(s5)
    return theta1, theta3, theta5


def cos_terms(q, P: ParamView):
    """cos(theta1 - gamma3) and cos(theta5) as printed in eq. (7).

    Both are non-negative square roots, i.e. |theta1 - gamma3| and |theta5| stay below
    pi/2, which holds over the whole stroke of Table 3's geometry (see
    :func:`workspace_margins`).
    """
    s1, _, s5 = arcsin_args(q, P)
    return ca.sqrt(1 - s1**2), ca.sqrt(1 - s5**2)


def fkm(q, P: ParamView):
    """Forward kinematics, eqs. (3) and (10): pos = (x_c, y_c) = r2 (sin theta1, -cos theta1),
    sin theta1 and cos theta1 algebraic (:func:`theta1_sin_cos`)."""
    _, r2 = lengths(q, P)
    sin1, cos1 = theta1_sin_cos(q, P)
    return ca.vertcat(r2 * sin1, -r2 * cos1)


def ikm(pos, P: ParamView):
    """Inverse kinematics, eqs. (4) and (10): q = (y1, y2) from pos = (x_c, y_c).

    Eq. (4) as printed, with its angle: not on the simulator's path (references are
    prepared once per run), and atan2 defines theta1 at the origin, where r2 = 0.
    """
    xc, yc = pos[0], pos[1]
    theta1 = ca.atan2(xc, -yc)
    r2 = -yc * ca.cos(theta1) + xc * ca.sin(theta1)
    r4 = ca.sqrt(P.d3**2 + P.d6**2 - 2 * P.d3 * P.d6 * ca.sin(theta1 - P.gamma3))
    return ca.vertcat(r4 - P.k1, r2 - P.k2)


def jacobian(q, P: ParamView):
    """Kinematic Jacobian of eq. (65): J[i, j] = d pos_i / d q_j (differentiated FKM)."""
    return ca.jacobian(fkm(q, P), q)


def workspace_margins(q, P: ParamView):
    """Margins that are positive inside the workspace, in this order:

    0: l1/2 - |y1|      (stroke of cylinder 1)
    1: l2/2 - |y2|      (stroke of cylinder 2)
    2: 1 - |s1|         (arcsin domain of theta1, eq. 2)
    3: 1 - |s3|         (arcsin domain of theta3)
    4: 1 - |s5|         (arcsin domain of theta5)
    """
    s1, s3, s5 = arcsin_args(q, P)
    return ca.vertcat(P.l1 / 2 - ca.fabs(q[0]), P.l2 / 2 - ca.fabs(q[1]),
                      1 - ca.fabs(s1), 1 - ca.fabs(s3), 1 - ca.fabs(s5))


