"""Kinematics built from a robot file (issue 24, section 2): frames, points, the task point, the cylinders.

Input: a validated :class:`birthsim_models.robot.Robot` (the data of ``robots/NAME.toml``, never a path);
output: CasADi SX expressions.  Pure: no I/O.  Everything here is the project's own derivation from the
file's conventions (:mod:`birthsim_models.robot`); the paper's equations it reproduces for BirthSIM are
named where they appear.

Tree coordinates.  The generalized coordinates of the tree are the joints', one per joint in the order of
the file (:meth:`Robot.coordinates`): a revolute joint's angle; a prismatic joint's coordinate, its
displacement minus its ``offset``; for a prismatic joint that is a cylinder, the piston position
y in [-stroke/2, stroke/2] (its displacement is ``offset + y``, eq. 10's r = y + k).  Every body frame is a
product of the joint transforms from ``ground`` (:func:`tree`)::

    R_child = R_parent Rpy(joint.rpy) Rot(axis, q)          revolute (Rodrigues' formula)
    t_child = t_parent + R_parent joint.origin               revolute
    R_child = R_parent Rpy(joint.rpy)                        prismatic
    t_child = t_parent + R_parent joint.origin + R_child axis (offset + q)

and a point ``at`` on a body is ``t + R at``.

The task coordinates (``[task]``) of the task point: x, y, z its position in the ground frame; roll,
pitch, yaw the orientation of its body.  When every joint from ``ground`` to that body turns about the
ground's z axis (its rpy has no roll or pitch, a revolute axis along +/-z: a planar chain), yaw is the sum
of the joint angles (signed by the axis) and of the rpy yaws, unwrapped (no jump at +/-pi, a smooth task
coordinate); otherwise roll, pitch, yaw are the Z-Y-X angles of R = Rz(yaw) Ry(pitch) Rx(roll) by atan2.

Cylinder lengths.  A cylinder that is a prismatic joint: length = offset + y with y its coordinate.  A
cylinder between two points: length = |p_to - p_from|.  The lever arms are the length Jacobian
dL/dq (row c: the generalized force per newton along cylinder c, :mod:`.robot_dynamics`).

Actuator coordinates: how a closed chain is handled.  A cylinder between two points closes a loop of the
tree (BirthSIM's triangle O0-A-B, paper Fig. 3): its length is an output of the tree coordinates, not a
constraint on them, so the tree stays open and its coordinates independent.  The models of today use the
piston positions y = (y_1, ..., y_n) as coordinates (``models/kinematics.py``: q = (y1, y2)); when the
number of cylinders equals the number of joints, :func:`actuated` gives the same description in the
actuator coordinates y (the file's cylinder order): q = phi(y), by the closed form below, and every
expression of the tree substituted (so the dynamics derived in y are the Lagrangian of the same bodies in
other coordinates, :mod:`.robot_dynamics`).  phi:

- a cylinder that is a prismatic joint: that joint's coordinate is its piston position, q_j = y_c;
- a cylinder between points whose length depends on one joint not yet known (the joints between its two
  bodies, below their common ancestor: the others move both points alike), solved in closed form, in
  the order that leaves one unknown each time (the others on its path are known, as expressions of y):
  - a revolute joint j of axis k: with b the child-side point (in j's child frame) and a the other point,
    both in j's frame before its rotation, Rodrigues' formula makes |a - Rot(k, theta) b|^2 = L^2 read
    alpha cos theta + beta sin theta = gamma, with alpha = a.b - (a.k)(k.b), beta = a.(k x b),
    gamma = (|a|^2 + |b|^2 - L^2)/2 - (a.k)(k.b), so

        theta = atan2(beta, alpha) + sigma acos(gamma / sqrt(alpha^2 + beta^2)),   sigma = +1 or -1;

    for BirthSIM (a = A, b = B) this is eq. (2)'s r4^2 = d3^2 + d6^2 - 2 d3 d6 sin(theta1 - gamma3), i.e.
    theta1 = gamma3 - asin((r4^2 - d3^2 - d6^2) / (2 d3 d6)) on the branch sigma the rule below picks;
  - a prismatic joint j (not a cylinder): |u - k w|^2 = L^2 with u = a - b, w = offset + q:
    w = k.u + sigma sqrt((k.u)^2 - |u|^2 + L^2);
- the branch sigma (the assembly of the loop, e.g. elbow up or down) is fixed once, at the reference pose
  (every piston at mid-stroke, y = 0): the solution that lies inside the joint's range [lower, upper]
  (a revolute angle shifted by a multiple of 2 pi into it, the same shift kept for all y); if both do,
  the one nearer the middle of the range (:data:`BRANCH_RULE`).  BirthSIM's theta1 (no limit of its
  own, [-pi, pi]) is 1.52 rad on today's branch and 3.10 rad on the other: today's is picked.
- a set of cylinders whose lengths couple two or more unknown joints each (a parallel platform) has no
  such sequence: :func:`actuated` refuses it in one line, and :func:`newton_tree_coordinates` solves
  pistons(q) = y for q by Newton's method (CasADi's ``rootfinder``, from a given guess: the previous
  state along a trajectory), whose Jacobian dq/dy = (dL/dq)^-1 is the implicit function's.  The
  dynamics in actuator coordinates need no phi at all when the state is kept in tree coordinates:
  :func:`birthsim_models.robot_dynamics.actuator_terms` writes them with (dL/dq)^-1.

Where the lever arm of the solving cylinder vanishes (gamma = +/-sqrt(alpha^2 + beta^2): the cylinder
through the joint's axis) phi is not differentiable: that is the singular configuration of the chain.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from . import robot as R

BRANCH_RULE = "inside the joint's range at y = 0; if both, nearer its middle"
NEWTON_ABSTOL = 1e-14    # the Newton solve of phi stops at |pistons(q) - y| (m) or a step (rad, m) below  [own]
NEWTON_MAX_ITER = 50     # iterations of that solve before it fails (quadratic convergence needs < 10)  [own]
PLANAR_TOL = 1e-12       # |roll|, |pitch|, |axis_x|, |axis_y| below which a joint counts as turning about z  [own]


class KinematicsError(ValueError):
    """A robot whose kinematics this module cannot build (one line naming the file and the cause)."""


@dataclass
class Kinematics:
    """The kinematics of a robot in the coordinates ``s`` (SX, n x 1) named ``names``.

    ``poses``: {body: (R 3x3, t 3x1)} in the ground frame; ``q``: the tree coordinates as expressions of s
    (s itself in tree coordinates); ``kind``: "tree" or "actuator"."""
    robot: R.Robot
    s: ca.SX
    names: list
    poses: dict
    q: ca.SX
    kind: str
    branches: dict = field(default_factory=dict)

    # --- points, the task point
    def point(self, name: str) -> ca.SX:
        """A named point in the ground frame (3x1)."""
        p = self.robot.points[name]
        Rb, t = self.poses[p["body"]]
        return t + Rb @ ca.DM(p["at"])

    def com(self, body: str) -> ca.SX:
        """A body's centre of mass in the ground frame (3x1)."""
        Rb, t = self.poses[body]
        return t + Rb @ ca.DM(self.robot.bodies[body]["com"])

    def task(self) -> ca.SX:
        """The task coordinates of ``[task]`` (m x 1), in the file's order."""
        pt = self.robot.task["point"]
        body = self.robot.points[pt]["body"]
        p = self.point(pt)
        out = []
        angles = None
        for c in self.robot.task["coordinates"]:
            if c in ("x", "y", "z"):
                out.append(p["xyz".index(c)])
                continue
            if angles is None:
                angles = self.orientation(body)
            out.append(angles[("roll", "pitch", "yaw").index(c)])
        return ca.vertcat(*out)

    def orientation(self, body: str):
        """(roll, pitch, yaw) of a body: unwrapped yaw of a planar chain, else Z-Y-X angles (module docstring)."""
        planar = _planar_yaw(self.robot, body)
        if planar is not None:
            const, terms = planar
            yaw = const + sum((sign * self.q[i] for i, sign in terms), ca.SX(0))
            return ca.SX(0), ca.SX(0), yaw
        Rb, _ = self.poses[body]
        return (ca.atan2(Rb[2, 1], Rb[2, 2]), ca.atan2(-Rb[2, 0], ca.sqrt(Rb[2, 1] ** 2 + Rb[2, 2] ** 2)),
                ca.atan2(Rb[1, 0], Rb[0, 0]))

    def task_jacobian(self) -> ca.SX:
        """d task / d s (m x n)."""
        return ca.jacobian(self.task(), self.s)

    # --- cylinders
    def lengths(self) -> ca.SX:
        """Each cylinder's length (file order): offset + y of its joint, or the distance of its points."""
        out = []
        for c in self.robot.cylinders.values():
            if c["type"] == "joint":
                out.append(c["offset"] + self.q[self.robot.coordinates().index(c["joint"])])
            else:
                d = self.point(c["to"]) - self.point(c["from"])
                out.append(ca.sqrt(ca.dot(d, d)))
        return ca.vertcat(*out)

    def pistons(self) -> ca.SX:
        """Each cylinder's piston position y = length - offset (eq. 10)."""
        return self.lengths() - ca.DM([c["offset"] for c in self.robot.cylinders.values()])

    def length_jacobian(self) -> ca.SX:
        """d length / d s (n_cyl x n): the lever arms."""
        return ca.jacobian(self.lengths(), self.s)

    def angular_jacobian(self, body: str) -> ca.SX:
        """J_w (3 x n) of a body: omega = J_w sdot in the ground frame, column i = vee(dR/ds_i R^T)."""
        Rb, _ = self.poses[body]
        cols = []
        for i in range(self.s.shape[0]):
            dR = ca.reshape(ca.jacobian(ca.vec(Rb), self.s[i]), 3, 3)
            W = dR @ Rb.T
            cols.append(ca.vertcat(W[2, 1], W[0, 2], W[1, 0]))
        return ca.horzcat(*cols) if cols else ca.SX(3, 0)


# ----------------------------------------------------------------------------- the tree
def rpy_sx(rpy) -> ca.DM:
    """Rpy(roll, pitch, yaw) = Rz(yaw) Ry(pitch) Rx(roll), a constant."""
    return ca.DM(R.rpy_matrix(rpy))


def axis_rotation_sx(axis, angle) -> ca.SX:
    """Rot(k, angle) = I + sin(angle) K + (1 - cos(angle)) K^2 (Rodrigues), k the unit ``axis``."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = ca.DM([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return ca.DM.eye(3) + ca.sin(angle) * K + (1 - ca.cos(angle)) * (K @ K)


def _unit(axis) -> np.ndarray:
    return np.asarray(axis, float) / np.linalg.norm(axis)


def joint_transform(r: R.Robot, name: str, qj) -> tuple:
    """(R, t) of a joint's child frame in its parent's frame at coordinate ``qj``."""
    j = r.joints[name]
    Rj = rpy_sx(j["rpy"])
    t = ca.DM(j["origin"])
    if j["type"] == "revolute":
        return Rj @ axis_rotation_sx(j["axis"], qj), t
    return Rj, t + Rj @ ca.DM(_unit(j["axis"])) * (R.joint_offset(r, name) + qj)


def _poses(r: R.Robot, q) -> dict:
    names = r.coordinates()
    poses = {R.GROUND: (ca.SX.eye(3), ca.SX.zeros(3, 1))}
    pending = list(names)
    while pending:
        for n in list(pending):
            j = r.joints[n]
            if j["parent"] not in poses:
                continue
            Rp, tp = poses[j["parent"]]
            Rc, tc = joint_transform(r, n, q[names.index(n)])
            poses[j["child"]] = (Rp @ Rc, tp + Rp @ tc)
            pending.remove(n)
    return poses


def tree(r: R.Robot) -> Kinematics:
    """The kinematics in the tree coordinates (one per joint, file order)."""
    names = r.coordinates()
    q = ca.SX.sym("q", len(names))
    return Kinematics(r, q, names, _poses(r, q), q, "tree")


def _planar_yaw(r: R.Robot, body: str):
    """(constant, [(coordinate index, sign)]) when every joint from ground to ``body`` turns about z, else None."""
    names = r.coordinates()
    const, terms = 0.0, []
    for jn in R._path_joints(r, body):
        j = r.joints[jn]
        roll, pitch, yaw = j["rpy"]
        if abs(math.remainder(roll, 2 * math.pi)) > PLANAR_TOL or abs(math.remainder(pitch, 2 * math.pi)) > PLANAR_TOL:
            return None
        const += yaw
        if j["type"] == "revolute":
            k = _unit(j["axis"])
            if abs(k[0]) > PLANAR_TOL or abs(k[1]) > PLANAR_TOL:
                return None
            terms.append((names.index(jn), float(np.sign(k[2]))))
    return const, terms


# ----------------------------------------------------------------------------- relative transforms
def _ancestors(r: R.Robot, body: str) -> list:
    """[body, its parent body, ..., ground]."""
    parent_of = {j["child"]: j["parent"] for j in r.joints.values()}
    out = [body]
    while out[-1] != R.GROUND:
        out.append(parent_of[out[-1]])
    return out


def _down(r: R.Robot, top: str, body: str, q) -> tuple:
    """(R, t) of ``body``'s frame in the frame of its ancestor ``top`` (the joints between them only)."""
    joint_of = {j["child"]: n for n, j in r.joints.items()}
    names = r.coordinates()
    chain = _ancestors(r, body)
    Rm, t = ca.SX.eye(3), ca.SX.zeros(3, 1)
    for b in reversed(chain[:chain.index(top)]):
        Rc, tc = joint_transform(r, joint_of[b], q[names.index(joint_of[b])])
        Rm, t = Rm @ Rc, t + Rm @ tc
    return Rm, t


def _point_in(r: R.Robot, top: str, point: str, q) -> ca.SX:
    p = r.points[point]
    Rm, t = _down(r, top, p["body"], q)
    return t + Rm @ ca.DM(p["at"])


def _common(r: R.Robot, a: str, b: str) -> str:
    aa = _ancestors(r, a)
    return next(x for x in _ancestors(r, b) if x in aa)


def path_joints(r: R.Robot, cylinder: str) -> list:
    """The joints whose coordinates a cylinder's length depends on (between its bodies and their common
    ancestor), file order; a joint cylinder: its joint."""
    c = r.cylinders[cylinder]
    if c["type"] == "joint":
        return [c["joint"]]
    joint_of = {j["child"]: n for n, j in r.joints.items()}
    ba, bb = r.points[c["from"]]["body"], r.points[c["to"]]["body"]
    top = _common(r, ba, bb)
    out = set()
    for b in (ba, bb):
        chain = _ancestors(r, b)
        out |= {joint_of[x] for x in chain[:chain.index(top)]}
    return [n for n in r.coordinates() if n in out]


def _solve_joint(r: R.Robot, cylinder: str, joint: str, L, q) -> tuple:
    """The two closed-form solutions (sigma = +1, -1) for ``joint`` from the cylinder's length L, as
    expressions of L and the other path coordinates in ``q`` (module docstring)."""
    c = r.cylinders[cylinder]
    j = r.joints[joint]
    ba = r.points[c["from"]]["body"]
    top = _common(r, ba, r.points[c["to"]]["body"])
    # the child-side point: the one whose body lies below the joint's child
    child_side, other = (c["from"], c["to"]) if j["child"] in _ancestors(r, ba) else (c["to"], c["from"])
    b = _point_in(r, j["child"], child_side, q)                        # in j's child frame
    # the other point in j's frame before its motion: parent's frame from the common ancestor, then the fixed part
    Rp, tp = _down(r, top, j["parent"], q)
    RJ, tJ = Rp @ rpy_sx(j["rpy"]), tp + Rp @ ca.DM(j["origin"])
    a = RJ.T @ (_point_in(r, top, other, q) - tJ)
    k = ca.DM(_unit(j["axis"]))
    if j["type"] == "revolute":
        ak, kb = ca.dot(a, k), ca.dot(k, b)
        alpha = ca.dot(a, b) - ak * kb
        beta = ca.dot(a, ca.cross(k, b))
        gamma = (ca.dot(a, a) + ca.dot(b, b) - L**2) / 2 - ak * kb
        phi = ca.atan2(beta, alpha)
        half = ca.acos(gamma / ca.sqrt(alpha**2 + beta**2))
        return phi + half, phi - half
    u = a - b
    ku = ca.dot(k, u)
    root = ca.sqrt(ku**2 - ca.dot(u, u) + L**2)
    off = R.joint_offset(r, joint)
    return ku + root - off, ku - root - off


def actuated(r: R.Robot) -> Kinematics:
    """The kinematics in the actuator coordinates y (the cylinders' piston positions, file order), with the
    tree coordinates q = phi(y) in closed form (module docstring); KinematicsError (one line) when the
    cylinders do not match the joints one to one or couple their unknowns."""
    names, cyls = r.coordinates(), list(r.cylinders)
    if len(cyls) != len(names):
        raise KinematicsError(f"{r.file}: {len(cyls)} cylinders for {len(names)} joints ({', '.join(names)}): the "
                              "piston positions are coordinates only when they are as many as the joints")
    y = ca.SX.sym("y", len(cyls))
    qt = ca.SX.sym("q", len(names))
    known: dict = {}                 # joint -> expression of y
    ref: dict = {}                   # joint -> value at y = 0
    branches: dict = {}
    for i, cn in enumerate(cyls):
        c = r.cylinders[cn]
        if c["type"] == "joint":
            known[c["joint"]], ref[c["joint"]] = y[i], 0.0
    todo = [i for i, cn in enumerate(cyls) if r.cylinders[cn]["type"] == "points"]
    while todo:
        for i in todo:
            unknown = [n for n in path_joints(r, cyls[i]) if n not in known]
            if len(unknown) == 1:
                break
        else:
            raise KinematicsError(f"{r.file}: cylinders {', '.join(cyls[i] for i in todo)}: each length depends on "
                                  "two or more joints no other cylinder fixes; no closed form "
                                  "(robot_kinematics.newton_tree_coordinates solves it from a guess)")
        jn = unknown[0]
        cn = cyls[i]
        L = r.cylinders[cn]["offset"] + y[i]
        sols = _solve_joint(r, cn, jn, L, qt)
        sub_from = [qt[names.index(n)] for n in known]
        sub_to = [known[n] for n in known]
        sols = [ca.substitute([s], sub_from, sub_to)[0] for s in sols] if sub_from else list(sols)
        f = ca.Function("sol", [y], sols)
        vals = [float(v) for v in f(ca.DM.zeros(len(cyls)))]
        jnt = r.joints[jn]
        lo, hi = R.joint_range(r, jn)
        cands = []
        for sigma, v, s in zip((1, -1), vals, sols, strict=True):
            if not math.isfinite(v):
                continue
            shift = 0.0
            if jnt["type"] == "revolute":
                shift = 2 * math.pi * math.ceil((lo - v) / (2 * math.pi) - 1e-12)      # smallest v + 2 pi n >= lo
            if lo <= v + shift <= hi:
                cands.append((abs(v + shift - (lo + hi) / 2), sigma, v + shift, s + shift))
        if not cands:
            raise KinematicsError(f"{r.file}: cylinders.{cn}: at mid-stroke no solution for joints.{jn} lies in its "
                                  f"range [{lo:g}, {hi:g}] (solutions {', '.join(f'{v:.6g}' for v in vals)})")
        _, sigma, v, s = min(cands)
        known[jn], ref[jn], branches[jn] = s, v, sigma
        todo.remove(i)
    q = ca.vertcat(*[known[n] for n in names])
    poses = {b: (ca.substitute(Rm, qt, q), ca.substitute(t, qt, q)) for b, (Rm, t) in _poses(r, qt).items()}
    return Kinematics(r, y, [f"y_{c}" for c in cyls], poses, q, "actuator", branches)


def newton_tree_coordinates(r: R.Robot) -> ca.Function:
    """phi by Newton's method: the Function ``phi_newton(x0, p) -> x``, x the tree coordinates q with
    pistons(q) = p (= y), from the guess x0 (CasADi ``rootfinder``, plugin newton, residual and step
    tolerance :data:`NEWTON_ABSTOL`, at most :data:`NEWTON_MAX_ITER` steps).  For any robot with as many
    cylinders as joints, closed form or not; the branch is the guess's.  KinematicsError when the counts
    differ."""
    k = tree(r)
    n, m = len(r.coordinates()), len(r.cylinders)
    if n != m:
        raise KinematicsError(f"{r.file}: {m} cylinders for {n} joints: no map from piston positions to the joints")
    y = ca.SX.sym("y", m)
    return ca.rootfinder("phi_newton", "newton", {"x": k.s, "p": y, "g": k.pistons() - y},
                         {"abstol": NEWTON_ABSTOL, "abstolStep": NEWTON_ABSTOL, "max_iter": NEWTON_MAX_ITER})
