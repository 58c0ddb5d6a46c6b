"""Closed-loop stiffness and damping tuning, section 6: eqs. (60), (62)-(64), (67).

Cartesian stiffnesses (K_clx, K_cly) become joint stiffnesses through the diagonal of
J^T diag(K_clx, K_cly) J (eq. 67); with the joint dampings (B_cl1, B_cl2) eq. (63) gives
the gains C1, C2 (cylinder 2) and C5, C6 (cylinder 1).  Eq. (64) is the condition for
real, positive gains; :func:`gains` returns its four margins (>= 0 when feasible) and
evaluates the square roots on max(Delta, 0) so an infeasible request yields finite
numbers that the runtime refuses by the margins, never NaN.

``m1 = M r2^2 / (d6^2 cos theta5)`` is the control model's inertia of cylinder 1 (18).
"""
from __future__ import annotations

import casadi as ca

from . import control_model as cm
from . import kinematics as kin
from ._sym import ParamView



def joint_stiffness(q, K_cart, P: ParamView, K_xy=None):
    """K_cl1, K_cl2 from K_clx, K_cly, eq. (67): the diagonal of J^T diag(K) J.

    With ``K_xy`` (the off-diagonal K_clxy of a full symmetric K_cart, not in the paper)
    the diagonal of J^T K_cart J.
    """
    J = kin.jacobian(q, P)
    Kc = ca.diag(K_cart) if K_xy is None else ca.blockcat([[K_cart[0], K_xy], [K_xy, K_cart[1]]])
    Kj = J.T @ Kc @ J
    return Kj[0, 0], Kj[1, 1]


def _pair(m, K, B):
    """The two roots of eq. (63) for inertia m, stiffness K, damping B, and the Delta."""
    delta = B**2 - 4 * m * (K - m)
    sq = ca.sqrt(ca.fmax(delta, 0))
    return (B + sq) / (2 * m), (B - sq) / (2 * m), delta


def gains(q, K_cart, B_cl, P: ParamView):
    """C1, C2, C5, C6, K_cl1, K_cl2 and the eq. (64) margins, at joint position q."""
    K1, K2 = joint_stiffness(q, K_cart, P)
    m1 = cm.inertia_cyl1(q, P)
    C1, C2, d2 = _pair(P.M, K2, B_cl[1])
    C5, C6, d1 = _pair(m1, K1, B_cl[0])
    margins = ca.vertcat(K1 - m1, K2 - P.M,
                         B_cl[0] - 2 * ca.sqrt(ca.fmax(m1 * (K1 - m1), 0)),
                         B_cl[1] - 2 * ca.sqrt(ca.fmax(P.M * (K2 - P.M), 0)))
    return ca.vertcat(C1, C2, C5, C6), ca.vertcat(K1, K2), margins


def closed_loop_from_gains(q, C, P: ParamView):
    """K_cl1, K_cl2 (eq. 60) and B_cl1, B_cl2 (eq. 62) that gains C = (C1, C2, C5, C6) give."""
    m1 = cm.inertia_cyl1(q, P)
    C1, C2, C5, C6 = C[0], C[1], C[2], C[3]
    return (ca.vertcat(m1 * (C5 * C6 + 1), P.M * (C1 * C2 + 1)),
            ca.vertcat(m1 * (C5 + C6), P.M * (C1 + C2)))


def _eig_sym2(a, b, d):
    """(lambda_min, lambda_max) of the symmetric 2x2 matrix [[a, b], [b, d]]."""
    mid, rad = (a + d) / 2, ca.sqrt(((a - d) / 2) ** 2 + b**2)
    return mid - rad, mid + rad


def cartesian_feasibility(q, K_cart, B_cl, K_xy, P: ParamView):
    """The full-model controller's tuning: joint stiffnesses diag(J^T K J) at q (eq. 67) and its margins.

    The full-model controller (:mod:`backstepping_full`) renders K_cart and
    B_cart = J^-T diag(B_cl) J^-1 directly, so its feasibility is not eq. (64) but three
    margins (layout ``full_tuning_margins``, each >= 0 when feasible):

    - lambda_min(K_cart) >= M (N/m) and lambda_min(B_cart) >= M (N s/m): both matrices
      positive definite with the floor eq. (64) puts on K_cl2 (> M), so that no mode is
      slower than 1 rad/s (stiffness) or 1 1/s (damping) -- a singular K_cart or a zero
      damping is refused;
    - sqrt(lambda_max(K_cart)/M) <= min(C3, C7) / ctl_full_bw_ratio: the natural frequency
      of the closed-loop mechanics below the force loops' rate (their errors decay at C3,
      C7).  The fast pole of an overdamped mode, about lambda_max(B_cart)/M, is not bounded
      here: the paper's designs run with the same pole (C1 ~ B_cl2/M, 250-500 1/s in
      section 7.2) above their force-loop rate, and so does this one (Table 4 within
      0.1 %, docs/findings.md).
    """
    K1, K2 = joint_stiffness(q, K_cart, P, K_xy)
    Kx, Ky = K_cart[0], K_cart[1]
    k_min, k_max = _eig_sym2(Kx, K_xy, Ky)
    Jinv = ca.inv(kin.jacobian(q, P))
    Bc = Jinv.T @ ca.diag(B_cl) @ Jinv
    b_min, _ = _eig_sym2(Bc[0, 0], Bc[0, 1], Bc[1, 1])
    omega = ca.sqrt(ca.fmax(k_max, 0) / P.M)
    margins = ca.vertcat(k_min - P.M, b_min - P.M, ca.fmin(P.C3, P.C7) / P.ctl_full_bw_ratio - omega)
    return ca.vertcat(K1, K2), margins
