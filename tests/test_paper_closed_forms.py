"""Acceptance 3: the derived models against the paper's closed forms.

The models derive M, C, G from the point-mass Lagrangian (dynamics.py types none of the
paper's eq. (6) or (9)); here the printed closed forms are typed in numpy and compared.
Also: the kinematics of eqs. (2)-(4) and (65), the gain tuning of section 6 through
eqs. (60), (62), (67), and the initial pneumatic stiffnesses of section 7.1.
"""
from __future__ import annotations

import numpy as np
import pytest

from birthsim_models import params

from conftest import FD_STEP, assert_close, central_difference, paper_geometry

N_POINTS = 50
P0 = params.as_dict(params.defaults())


# ----------------------------------------------------------------------------- kinematics

def test_passive_joints_and_fkm_eqs_2_3(lib, sampler):
    for _ in range(N_POINTS):
        q = sampler.q()
        r4, r2, th1, th3, th5, _, _ = paper_geometry(q)
        assert_close(lib.passive_joints(q=q), [th1, th3, th5], rtol=1e-13, scale=1.0, what=f"eq. (2) at q={q}")
        # eq. (3): x_c = r2 sin th1, y_c = -r2 cos th1
        assert_close(lib.fkm(q=q), [r2 * np.sin(th1), -r2 * np.cos(th1)], rtol=1e-13, scale=0.1,
                     what=f"eq. (3) at q={q}")


def test_ikm_eq_4(lib, sampler):
    for _ in range(N_POINTS):
        xc, yc = pos = sampler.pos()
        th1 = np.arctan2(xc, -yc)
        r2 = -yc * np.cos(th1) + xc * np.sin(th1)
        d3, d6 = P0["d3"], P0["d6"]
        r4 = np.sqrt(d3**2 + d6**2 - 2 * d3 * d6 * np.sin(th1 - P0["gamma3"]))
        assert_close(lib.ikm(pos=pos), [r4 - P0["k1"], r2 - P0["k2"]], rtol=1e-13, scale=0.1,
                     what=f"eq. (4) at pos={pos}")


def test_ikm_after_fkm_and_fkm_after_ikm(lib, sampler):
    """Round trips to 1e-12 m (a pure rounding bound on lengths of about 0.5 m)."""
    for _ in range(N_POINTS):
        q = sampler.q()
        err = np.abs(lib.ikm(pos=lib.fkm(q=q)) - q)
        assert np.all(err <= 1e-12), f"IKM(FKM(q)) - q = {err} m at q = {q}"
        pos = sampler.pos()
        err = np.abs(lib.fkm(q=lib.ikm(pos=pos)) - pos)
        assert np.all(err <= 1e-12), f"FKM(IKM(pos)) - pos = {err} m at pos = {pos}"


def test_jacobian_is_derivative_of_fkm(lib, sampler):
    """Eq. (65): J[i, j] = d pos_i / d q_j, against central differences of fkm (step eps^(1/3) x 0.1 m)."""
    for _ in range(N_POINTS):
        q = sampler.q(inset=1e-6)
        fd = central_difference(lambda qq: lib.fkm(q=qq), q, FD_STEP * 0.1)
        assert_close(fd, lib.jacobian(q=q), rtol=1e-8, scale=1.0, what=f"J at q={q}")


# ----------------------------------------------------------------------------- dynamics

def test_mass_matrix_eq_6(lib, sampler):
    """M11 = M r2^2 r4 / (d3 d6^2 cos(th1 - g3) cos th5), M12 = M21 = 0, M22 = M (eq. 6, cos from eq. 7)."""
    M = P0["M"]
    for _ in range(N_POINTS):
        q = sampler.q()
        r4, r2, _, _, _, c13, c5 = paper_geometry(q)
        want = np.array([[M * r2**2 * r4 / (P0["d3"] * P0["d6"] ** 2 * c13 * c5), 0.0], [0.0, M]])
        assert_close(lib.mass_matrix(q=q), want, rtol=1e-12, scale=M, what=f"M(q) vs eq. (6) at q={q}")


def test_coriolis_eq_6(lib, sampler):
    """C of eq. (6), joint order (cylinder 1 = r4, cylinder 2 = r2), r4dot = v1, r2dot = v2:

    C1 = [2 r2dot r4 + r2 r4dot (r4^2 (r4^2 - d3^2 - d6^2) / (2 d3^2 d6^2 cos^2(th1 - g3)) + 1)]
         * M r2 r4dot / (d3 d6^2 cos(th1 - g3) cos th5)
    C2 = -M r4dot^2 r4^2 r2 / (d3^2 d6^2 cos^2(th1 - g3))
    """
    M, d3, d6 = P0["M"], P0["d3"], P0["d6"]
    for _ in range(N_POINTS):
        q, qdot = sampler.q(), sampler.qdot()
        r4, r2, _, _, _, c13, c5 = paper_geometry(q)
        r4d, r2d = qdot
        C1 = (2 * r2d * r4 + r2 * r4d * (r4**2 * (r4**2 - d3**2 - d6**2) / (2 * d3**2 * d6**2 * c13**2) + 1)) \
            * M * r2 * r4d / (d3 * d6**2 * c13 * c5)
        C2 = -M * r4d**2 * r4**2 * r2 / (d3**2 * d6**2 * c13**2)
        # scale: M times a centripetal acceleration v^2 / r with v = 0.5 m/s, r = 0.25 m
        assert_close(lib.coriolis(q=q, qdot=qdot), [C1, C2], rtol=1e-11, scale=M * 0.5**2 / 0.25,
                     what=f"C(q, qdot) vs eq. (6) at q={q}, qdot={qdot}")


def test_gravity_eq_9(lib, sampler):
    """G1 = -M g r2 sin th1 / (d6 cos th5), G2 = -M g cos th1 (eq. 9)."""
    M, g = P0["M"], P0["g"]
    for _ in range(N_POINTS):
        q = sampler.q()
        _, r2, th1, _, _, _, c5 = paper_geometry(q)
        want = [-M * g * r2 * np.sin(th1) / (P0["d6"] * c5), -M * g * np.cos(th1)]
        assert_close(lib.gravity(q=q), want, rtol=1e-12, scale=M * g, what=f"G(q) vs eq. (9) at q={q}")


# ----------------------------------------------------------------------------- tuning

def test_gain_tuning_reproduces_the_request(lib, sampler):
    """C1, C2, C5, C6 of eq. (63) give back the requested closed loop through eqs. (60), (62).

    K_cl1, K_cl2 are the diagonal of J^T diag(K_clx, K_cly) J (eq. 67, J from the library);
    m1 = M r2^2 / (d6^2 cos th5) (eqs. 60, 62); K_cl2 = M (C1 C2 + 1), K_cl1 = m1 (C5 C6 + 1),
    B_cl2 = M (C1 + C2), B_cl1 = m1 (C5 + C6).
    """
    M = P0["M"]
    for _ in range(N_POINTS):
        q, K_cart = sampler.q(), sampler.K_cart()
        B_cl = sampler.B_cl(q, K_cart)
        g = lib.gain_tuning(q=q, K_cart=K_cart, B_cl=B_cl)
        C = np.array([g.C1, g.C2, g.C5, g.C6], dtype=float)
        assert np.all(C > 0) and np.all(g.margins >= 0), (C, g.margins)
        J = lib.jacobian(q=q)
        K_joint = np.diag(J.T @ np.diag(K_cart) @ J)
        assert_close([g.K_cl1, g.K_cl2], K_joint, rtol=1e-12, what=f"eq. (67) at q={q}, K={K_cart}")
        _, r2, _, _, _, _, c5 = paper_geometry(q)
        m1 = M * r2**2 / (P0["d6"] ** 2 * c5)
        K60 = [m1 * (C[2] * C[3] + 1), M * (C[0] * C[1] + 1)]
        B62 = [m1 * (C[2] + C[3]), M * (C[0] + C[1])]
        assert_close(K60, K_joint, rtol=1e-10, what=f"eq. (60) at q={q}")
        assert_close(B62, B_cl, rtol=1e-10, what=f"eq. (62) at q={q}")
        back = lib.closed_loop_from_gains(q=q, C=C)
        assert_close(back.K_cl, K_joint, rtol=1e-10, what=f"closed_loop_from_gains K_cl at q={q}")
        assert_close(back.B_cl, B_cl, rtol=1e-10, what=f"closed_loop_from_gains B_cl at q={q}")


def test_gain_tuning_at_the_feasibility_bound(lib, sampler):
    """Eq. (64) with equality (Delta = 0): the double roots C1 = C2 = B_cl2/(2M), C5 = C6 = B_cl1/(2 m1)."""
    for _ in range(10):
        q, K_cart = sampler.q(), sampler.K_cart()
        B = sampler.B_bound(q, K_cart)
        g = lib.gain_tuning(q=q, K_cart=K_cart, B_cl=B)
        _, r2, _, _, _, _, c5 = paper_geometry(q)
        m1 = P0["M"] * r2**2 / (P0["d6"] ** 2 * c5)
        assert_close(g.margins[2:], [0.0, 0.0], rtol=1e-9, scale=B, what="margins at the bound")
        # sqrt(Delta) with Delta = O(eps B^2): the two roots agree to about sqrt(eps) relative
        assert_close([g.C1, g.C2], [B[1] / (2 * P0["M"])] * 2, rtol=1e-6, what="C1, C2 at the bound")
        assert_close([g.C5, g.C6], [B[0] / (2 * m1)] * 2, rtol=1e-6, what="C5, C6 at the bound")


# ----------------------------------------------------------------------------- section 7.1

@pytest.mark.parametrize("index, paper_value", [(0, 1091.0), (1, 540.0)])
def test_initial_pneumatic_stiffness_section_7_1(lib, index, paper_value):
    """K_pneu1(0) = 1091 N/m, K_pneu2(0) = 540 N/m (section 7.1) at x_c = 0.281 m, y_c = -0.010 m
    with all chambers at atmospheric pressure, eq. (15) with k = ctl_k = 1.2 (NOTES 4).

    Tolerance 2 %: the paper prints 3-4 digits and does not state its k and T; the model
    gives about 1093 and 546 N/m (0.2 % and 1.2 % above).
    """
    q = lib.ikm(pos=np.array([0.281, -0.010]))
    K = lib.k_pneu(q=q, P=np.full(4, P0["P_atm"]))
    assert abs(K[index] - paper_value) <= 0.02 * paper_value, f"K_pneu{index + 1}(0) = {K[index]:.1f} N/m"
