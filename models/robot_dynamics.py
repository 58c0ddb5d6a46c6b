"""Lagrangian dynamics of the bodies of a robot file (issue 24, section 2), derived, not typed.

Input: a :class:`birthsim_models.robot_kinematics.Kinematics` (the tree coordinates q, or the actuator
coordinates y of :func:`~birthsim_models.robot_kinematics.actuated`); output: CasADi SX.  Pure: no I/O.

The bodies of the file: a point mass m at its ``com``; a rigid body with mass m, ``com`` c and inertia I_c
about the centre of mass in body axes.  With p_b(s) the centre of mass in the ground frame, J_v = dp_b/ds
and J_w its angular Jacobian (omega = J_w sdot, column i = vee(dR/ds_i R^T)), the kinetic and potential
energies are (the project's derivation, the general form of the paper's section 3.2)

    T = 1/2 sdot^T M(s) sdot,   M(s) = sum_b m_b J_v^T J_v + J_w^T R_b I_c R_b^T J_w,
    V = - sum_b m_b g . p_b            (g: the file's gravity vector, ground frame),

and Lagrange's equations d/dt dL/dsdot - dL/ds = Q give the paper's eq. (5) form

    M(s) sddot + C(s, sdot) sdot + G(s) = Q,
    C(s, sdot) sdot = (dM/dt) sdot - 1/2 d(sdot^T M sdot)/ds,     G(s) = dV/ds,

both by CasADi's derivatives (``jtimes`` for dM/dt sdot, ``gradient``): the Christoffel form of C sdot
without forming the symbols.  For BirthSIM (massless link 1, M at O2) this is M J^T J, M J^T Jdot qdot and
M g J^T e_y of ``models/dynamics.py`` (tests/test_robot_mechanics.py compares them).

Generalized forces, by virtual work (the project's derivation):

- a cylinder pushing with F_c (N, positive extending) along its line: Q = (dL/ds)^T F, dL/ds the length
  Jacobian (the lever arms; for a prismatic-joint cylinder a unit row): :func:`cylinder_forces`;
- a force on the task point: Q = J_task^T F_task, F_task in the task coordinates (N along x, y, z; N m
  about the orientation's axes, exact for a planar chain's yaw, whose rate is omega_z): :func:`task_force`;
  and a force vector on any point: Q = (dp/ds)^T F (:func:`point_force`).

In actuator coordinates the bodies' poses are the tree's at q = phi(y), so M_y = Jphi^T M_q Jphi and
G_y = Jphi^T G_q hold (the same Lagrangian in other coordinates; checked by the tests).  Without phi
(:func:`actuator_terms`, the project's derivation): with y = L(q) - offset, ydot = J_L qdot and
yddot = J_L qddot + Jdot_L qdot, the tree's equations premultiplied by J_L^-T read

    M_y yddot + C_y ydot + G_y = F,   M_y = J_L^-T M_q J_L^-1,   G_y = J_L^-T G_q,
    C_y ydot = J_L^-T (C_q qdot - M_q J_L^-1 Jdot_L qdot),         qdot = J_L^-1 ydot,

F the cylinders' forces: the actuator-coordinate terms at a tree state (q, qdot), for a robot whose loops
have no closed form (a state integrated in q; the pistons are outputs).
"""
from __future__ import annotations

import casadi as ca

from .robot_kinematics import Kinematics


def _inertia_matrix(I6) -> ca.DM:
    Ixx, Iyy, Izz, Ixy, Ixz, Iyz = I6
    return ca.DM([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])


def mass_matrix(kin: Kinematics) -> ca.SX:
    """M(s) (n x n) of all bodies (translation of the centre of mass, and rotation of the rigid ones)."""
    n = kin.s.shape[0]
    M = ca.SX.zeros(n, n)
    for name, b in kin.robot.bodies.items():
        if b["mass"] > 0:
            Jv = ca.jacobian(kin.com(name), kin.s)
            M = M + b["mass"] * (Jv.T @ Jv)
        if b["type"] == "rigid" and any(v != 0 for v in b["inertia"]):
            Rb, _ = kin.poses[name]
            Jw = kin.angular_jacobian(name)
            M = M + Jw.T @ (Rb @ _inertia_matrix(b["inertia"]) @ Rb.T) @ Jw
    return M


def kinetic_energy(kin: Kinematics, sdot) -> ca.SX:
    """T = 1/2 sdot^T M(s) sdot (J)."""
    return 0.5 * sdot.T @ mass_matrix(kin) @ sdot


def potential(kin: Kinematics) -> ca.SX:
    """V = - sum_b m_b g . p_b (J), zero with every centre of mass at the ground frame's origin."""
    g = ca.DM(kin.robot.environment["gravity"])
    V = ca.SX(0)
    for name, b in kin.robot.bodies.items():
        if b["mass"] > 0:
            V = V - b["mass"] * ca.dot(g, kin.com(name))
    return V


def coriolis(kin: Kinematics, sdot) -> ca.SX:
    """C(s, sdot) sdot = (dM/dt) sdot - 1/2 d(sdot^T M sdot)/ds (N or N m per coordinate)."""
    M = mass_matrix(kin)
    return ca.jtimes(M @ sdot, kin.s, sdot) - ca.gradient(0.5 * sdot.T @ M @ sdot, kin.s)


def gravity(kin: Kinematics) -> ca.SX:
    """G(s) = dV/ds."""
    return ca.gradient(potential(kin), kin.s)


def cylinder_forces(kin: Kinematics, F) -> ca.SX:
    """Q = (dL/ds)^T F of the cylinders' forces F (n_cyl x 1, N, positive extending)."""
    return kin.length_jacobian().T @ F


def task_force(kin: Kinematics, F) -> ca.SX:
    """Q = J_task^T F of a force in the task coordinates (m x 1)."""
    return kin.task_jacobian().T @ F


def point_force(kin: Kinematics, point: str, F) -> ca.SX:
    """Q = (dp/ds)^T F of a force F (3 x 1, ground frame, N) on a named point."""
    return ca.jacobian(kin.point(point), kin.s).T @ F


def forward_dynamics(kin: Kinematics, sdot, Q) -> ca.SX:
    """sddot = M^-1 (Q - C sdot - G) (a linear solve of the symbolic M)."""
    return ca.solve(mass_matrix(kin), Q - coriolis(kin, sdot) - gravity(kin))


def energy(kin: Kinematics, sdot) -> ca.SX:
    """T + V (J): conserved without actuation, friction and external force."""
    return kinetic_energy(kin, sdot) + potential(kin)


def actuator_terms(kin: Kinematics, qdot):
    """(M_y, C_y ydot, G_y) at the tree state (q, qdot) of ``kin`` (tree coordinates): the dynamics in the
    piston positions y without their inverse map (module docstring); J_L must be square and regular."""
    if kin.kind != "tree":
        raise ValueError("actuator_terms takes the kinematics in tree coordinates (robot_kinematics.tree)")
    JL = kin.length_jacobian()
    if JL.shape[0] != JL.shape[1]:
        raise ValueError(f"{kin.robot.file}: {JL.shape[0]} cylinders for {JL.shape[1]} joints: no actuator "
                         "coordinates")
    Mq = mass_matrix(kin)
    JLinv = ca.solve(JL, ca.SX.eye(JL.shape[0]))
    bias = ca.jtimes(JL @ qdot, kin.s, qdot)                         # Jdot_L qdot
    M_y = JLinv.T @ Mq @ JLinv
    C_y = JLinv.T @ (coriolis(kin, qdot) - Mq @ (JLinv @ bias))
    return M_y, C_y, JLinv.T @ gravity(kin)
