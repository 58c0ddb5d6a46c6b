"""The mechanics built from robot files (issue 24, sections 2 and 4): ``models/robot_kinematics.py`` and
``models/robot_dynamics.py`` against today's models, an independent derivation, physics and differences.

- BirthSIM (``robots/birthsim.toml``) in the actuator coordinates (y1, y2): the task point, the cylinder
  lengths, both Jacobians, the passive angle and M, C qdot, G equal today's ``models/kinematics.py`` and
  ``models/dynamics.py`` at 300 seeded states to 1e-12 (relative, and absolute relative to each element's
  range over the states);
- the three-link arm (``robots/arm_3link.toml``): M, C qdot, G, the task coordinates, the cylinder lengths
  and their Jacobians equal a ``sympy.physics.mechanics`` derivation (frames, rigid bodies, LagrangesMethod)
  to 1e-10 at 300 states; in the actuator coordinates the same Lagrangian (M_y = Jphi^T M_q Jphi, ...) and
  phi inverts the cylinder lengths; without actuation the energy is conserved over 10 s (DOP853 on the
  compiled functions);
- a spatial robot (rpy turns, a skew revolute axis, a tilted prismatic cylinder, full inertia tensors,
  gravity off every axis): M, C qdot, G, the task point and its body's rotation equal a
  ``sympy.physics.mechanics`` derivation to 1e-10, and its Z-Y-X task angles rebuild that rotation;
- every body frame and point of the four robots equals the NumPy evaluator of ``birthsim_models.robot``;
- the 1-DOF bench: M is the moving mass, C = 0, G = 0 (horizontal);
- every task and length Jacobian against central differences, both coordinate sets, the three robots;
- the actuator-coordinate terms written with (dL/dq)^-1 at a tree state equal those derived in y;
- a robot whose cylinders do not match its joints one to one is refused in one line; one whose loops
  couple two joints per cylinder is refused by the closed form and inverted by Newton's method.

``python tests/test_robot_mechanics.py`` prints the measured differences of each check.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from birthsim_codegen import robot_file
from birthsim_models import robot as R
from birthsim_models import robot_dynamics as D
from birthsim_models import robot_kinematics as K
from conftest import casadi_rows

N_STATES = 300
SEED = 2024
TOL_TODAY = 1e-12        # issue 24 section 4: BirthSIM's generated functions equal today's to 1e-12
TOL_SYMPY = 1e-10        # issue 24 section 4: the arm's mechanics equal an independent derivation to 1e-10
TOL_ENERGY = 1e-8        # issue 24 section 4: relative energy drift over 10 s
T_ENERGY = 10.0          # s
FD_STEP = np.finfo(float).eps ** (1 / 3)
TOL_FD = 1e-8            # central differences at h = eps^(1/3) x (half the coordinate's range): truncation and
#                          rounding ~ 1e-11 of the Jacobian's largest entry


def _load(name):
    return robot_file.load(name)


def compare(new, ref, tol):
    """(max abs, max rel) of new - ref over (points, elements); asserts |new - ref| <= tol (|ref| + scale), scale
    the larger of the element's range (its largest |ref| over the points) and the output's size at that point
    (its largest |ref| element): an element that cancels to rounding (BirthSIM's M_12, ~3e-16 of M_22 = 2 kg,
    in today's M as in the new one) is judged on the output's scale, not on its own noise; rel = the ratio."""
    new, ref = np.asarray(new, float), np.asarray(ref, float)
    assert new.shape == ref.shape, (new.shape, ref.shape)
    assert np.all(np.isfinite(new)) and np.all(np.isfinite(ref))
    a = np.abs(ref).reshape(ref.shape[0], -1)
    scale = np.maximum(a.max(axis=0, keepdims=True), a.max(axis=1, keepdims=True)).reshape(ref.shape)
    err = np.abs(new - ref)
    rel = err / np.maximum(np.abs(ref) + scale, 1e-300)
    assert np.all(err <= tol * (np.abs(ref) + scale)), f"max abs {err.max():.3g}, max rel {rel.max():.3g} > {tol:g}"
    return float(err.max()), float(rel.max())


_batch = casadi_rows


def _funcs(kin):
    """One compiled-in-memory Function of everything: task, J_task, lengths, J_L, q, M, C sdot, G, V."""
    sd = ca.SX.sym("sd", kin.s.shape[0])
    return ca.Function("mech", [kin.s, sd],
                       [kin.task(), kin.task_jacobian(), kin.lengths(), kin.length_jacobian(), kin.q,
                        D.mass_matrix(kin), D.coriolis(kin, sd), D.gravity(kin), D.potential(kin)],
                       ["s", "sd"], ["task", "J", "L", "JL", "q", "M", "C", "G", "V"])


# ----------------------------------------------------------------------------- BirthSIM against today
def birthsim_measure():
    from birthsim_models import dynamics as dyn
    from birthsim_models import kinematics as kin
    from birthsim_models import params
    from birthsim_models._sym import ParamView
    r = _load("birthsim")
    a = K.actuated(r)
    P = ParamView(ca.DM(params.defaults()))
    q, qd = ca.SX.sym("q", 2), ca.SX.sym("qd", 2)
    today = ca.Function("today", [q, qd], [kin.fkm(q, P), kin.jacobian(q, P), ca.vertcat(*kin.lengths(q, P)),
                                           ca.SX.eye(2), ca.vertcat(kin.passive_joints(q, P)[0], q[1]),
                                           dyn.mass_matrix(q, P), dyn.coriolis(q, qd, P), dyn.gravity(q, P),
                                           dyn.potential(q, P)])
    rng = np.random.default_rng(SEED)
    half = 0.95 * np.array([r.cylinders[c]["stroke"] / 2 for c in r.cylinders])
    Y = rng.uniform(-half, half, (N_STATES, 2))
    Yd = rng.uniform(-0.5, 0.5, (N_STATES, 2))
    new, ref = _batch(_funcs(a), Y, Yd), _batch(today, Y, Yd)
    names = ("task", "J", "L", "JL", "q", "M", "C", "G", "V")
    return {n: compare(x, y, TOL_TODAY) for n, x, y in zip(names, new, ref, strict=True)}, a


def test_birthsim_equals_todays_models():
    """FKM (eq. 3), J (eq. 65), r4, r2 (eq. 10), theta1 (eq. 2) and M, C qdot, G of eq. (5) at 300 states."""
    res, a = birthsim_measure()
    assert set(res) == {"task", "J", "L", "JL", "q", "M", "C", "G", "V"}
    assert a.names == ["y_1", "y_2"] and a.branches == {"theta1": -1}


# ----------------------------------------------------------------------------- the arm against sympy.physics.mechanics
def sympy_arm(r):
    """The arm's mechanics by sympy.physics.mechanics from the file's numbers (its own frames and bodies):
    numpy functions of (q, qd) for M, C qd, G, the task (x, y, yaw), the cylinder lengths and their Jacobians."""
    import sympy as sp
    from sympy.physics import mechanics as me
    q = me.dynamicsymbols("q1:4")
    qd = me.dynamicsymbols("q1:4", 1)
    N = me.ReferenceFrame("N")
    O = me.Point("O")
    O.set_vel(N, 0)
    g = sp.Float(-r.environment["gravity"][1])
    frames, origins, bodies = [], [], []
    parent_frame, parent_origin = N, O
    for i, (jn, bn) in enumerate((("theta1", "link1"), ("theta2", "link2"), ("theta3", "link3"))):
        j, b = r.joints[jn], r.bodies[bn]
        F = parent_frame.orientnew(f"A{i + 1}", "Axis", [q[i], parent_frame.z])
        F.set_ang_vel(parent_frame, qd[i] * parent_frame.z)
        Oi = parent_origin.locatenew(f"O{i + 1}", j["origin"][0] * parent_frame.x + j["origin"][1] * parent_frame.y)
        Oi.v2pt_theory(parent_origin, N, parent_frame)
        G = Oi.locatenew(f"G{i + 1}", b["com"][0] * F.x + b["com"][1] * F.y)
        G.v2pt_theory(Oi, N, F)
        Ixx, Iyy, Izz, Ixy, Ixz, Iyz = b["inertia"]
        body = me.RigidBody(bn, G, F, b["mass"], (me.inertia(F, Ixx, Iyy, Izz, Ixy, Iyz, Ixz), G))
        body.potential_energy = b["mass"] * g * G.pos_from(O).dot(N.y)
        frames.append(F)
        origins.append(Oi)
        bodies.append(body)
        parent_frame, parent_origin = F, Oi
    frame_of = {"ground": (N, O), "link1": (frames[0], origins[0]), "link2": (frames[1], origins[1]),
                "link3": (frames[2], origins[2])}

    def pos(point):
        p = r.points[point]
        F, Oi = frame_of[p["body"]]
        return Oi.pos_from(O) + p["at"][0] * F.x + p["at"][1] * F.y

    L = me.Lagrangian(N, *bodies)
    lm = me.LagrangesMethod(L, q)
    lm.form_lagranges_equations()
    Mq = lm.mass_matrix
    forcing = lm.forcing                              # = -(C qd + G): no generalized forces
    Gq = -forcing.subs({v: 0 for v in qd})
    Cq = -forcing - Gq
    tip = pos("tip")
    task = sp.Matrix([tip.dot(N.x), tip.dot(N.y), q[0] + q[1] + q[2]])
    lengths = sp.Matrix([(pos(c["to"]) - pos(c["from"])).magnitude() for c in r.cylinders.values()])
    qs, qds = sp.symbols("q1:4"), sp.symbols("qd1:4")
    sub = dict(zip(qd, qds, strict=True)) | dict(zip(q, qs, strict=True))
    exprs = [task, task.jacobian(q), lengths, lengths.jacobian(q), Mq, Cq, Gq]
    exprs = [sp.Matrix(e).subs(sub) for e in exprs]
    return sp.lambdify([qs, qds], exprs, "numpy")


def arm_measure():
    r = _load("arm_3link")
    k = K.tree(r)
    f = _funcs(k)
    ref = sympy_arm(r)
    rng = np.random.default_rng(SEED + 1)
    Q = rng.uniform(-0.9, 0.9, (N_STATES, 3))
    Qd = rng.uniform(-2.0, 2.0, (N_STATES, 3))
    new = _batch(f, Q, Qd)
    sym = [np.stack([np.array(ref(Q[i], Qd[i])[m], float) for i in range(N_STATES)]) for m in range(7)]
    pairs = {"task": (new[0], sym[0][:, :, 0]), "J": (new[1], sym[1]), "L": (new[2], sym[2][:, :, 0]),
             "JL": (new[3], sym[3]), "M": (new[5], sym[4]), "C": (new[6], sym[5][:, :, 0]),
             "G": (new[7], sym[6][:, :, 0])}
    return {n: compare(a, b, TOL_SYMPY) for n, (a, b) in pairs.items()}


def test_arm_equals_sympy_mechanics():
    res = arm_measure()
    assert set(res) == {"task", "J", "L", "JL", "M", "C", "G"}


def actuator_measure(name="arm_3link"):
    """A robot in its actuator coordinates y: lengths(phi(y)) - offset = y; M_y = Jphi^T M_q Jphi; G_y = Jphi^T G_q;
    C_y ydot = Jphi^T (M_q Jphidot ydot + C_q qdot), qdot = Jphi ydot (the same Lagrangian)."""
    r = _load(name)
    a, k = K.actuated(r), K.tree(r)
    y, yd = a.s, ca.SX.sym("yd", a.s.shape[0])
    Jphi = ca.jacobian(a.q, y)
    qd = Jphi @ yd
    sub = lambda e: ca.substitute(e, k.s, a.q)                      # noqa: E731
    Mq, Gq = sub(D.mass_matrix(k)), sub(D.gravity(k))
    v = ca.SX.sym("v", k.s.shape[0])
    Cq = ca.substitute(sub(D.coriolis(k, v)), v, qd)
    bias = ca.jtimes(Jphi @ yd, y, yd)
    f_new = ca.Function("new", [y, yd], [a.pistons(), D.mass_matrix(a), D.gravity(a), D.coriolis(a, yd)])
    f_ref = ca.Function("ref", [y, yd], [y, Jphi.T @ Mq @ Jphi, Jphi.T @ Gq, Jphi.T @ (Mq @ bias + Cq)])
    rng = np.random.default_rng(SEED + 2)
    half = 0.95 * np.array([c["stroke"] / 2 for c in r.cylinders.values()])
    Y = rng.uniform(-half, half, (N_STATES, len(half)))
    Yd = rng.uniform(-0.5, 0.5, (N_STATES, len(half)))
    new, ref = _batch(f_new, Y, Yd), _batch(f_ref, Y, Yd)
    return {n: compare(x, z, TOL_SYMPY) for n, x, z in zip(("y", "M", "G", "C"), new, ref, strict=True)}


@pytest.mark.parametrize("name", ["arm_3link", "birthsim"])
def test_actuator_coordinates_are_the_same_lagrangian(name):
    assert set(actuator_measure(name)) == {"y", "M", "G", "C"}


def terms_measure(name):
    """The actuator-coordinate terms at the tree state (q, qdot) = (phi(y), Jphi ydot) without phi
    (robot_dynamics.actuator_terms) against those derived in y (the closed-form phi), 300 states."""
    r = _load(name)
    a, k = K.actuated(r), K.tree(r)
    yd, v = ca.SX.sym("yd", a.s.shape[0]), ca.SX.sym("v", k.s.shape[0])
    My, Cy, Gy = D.actuator_terms(k, v)
    qd = ca.jacobian(a.q, a.s) @ yd
    at = [ca.substitute(ca.substitute(e, v, qd), k.s, a.q) for e in (My, Cy, Gy)]
    f_new = ca.Function("new", [a.s, yd], at)
    f_ref = ca.Function("ref", [a.s, yd], [D.mass_matrix(a), D.coriolis(a, yd), D.gravity(a)])
    rng = np.random.default_rng(SEED + 5)
    half = 0.95 * np.array([c["stroke"] / 2 for c in r.cylinders.values()])
    Y = rng.uniform(-half, half, (N_STATES, len(half)))
    Yd = rng.uniform(-0.5, 0.5, (N_STATES, len(half)))
    new, ref = _batch(f_new, Y, Yd), _batch(f_ref, Y, Yd)
    tol = TOL_TODAY if name == "birthsim" else TOL_SYMPY
    return {n: compare(x, z, tol) for n, x, z in zip(("M", "C", "G"), new, ref, strict=True)}


@pytest.mark.parametrize("name", ["arm_3link", "birthsim"])
def test_actuator_terms_need_no_inverse_map(name):
    assert set(terms_measure(name)) == {"M", "C", "G"}


def _coupled_2r():
    """A planar 2R arm (links 0.5, 0.3 m, point masses 1 kg at the link ends) with both cylinders between the
    ground and link 2: each length depends on both joints (no closed form in sequence).  Each cylinder's
    offset is its length at the pose Q0 and its stroke 0.02 m."""
    def rot(a):
        return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])

    def tip(q, at):
        return rot(q[0]) @ (np.array([0.5, 0.0]) + rot(q[1]) @ np.asarray(at))

    ground = {"G1": (0.0, 0.1), "G2": (0.0, -0.1)}
    link2 = {"T1": (0.3, 0.05), "T2": (0.3, -0.05)}
    offs = [float(np.linalg.norm(tip(Q0, link2[t]) - np.asarray(ground[g]))) for g, t in (("G1", "T1"), ("G2", "T2"))]
    cyl = {"type": "points", "stroke": 0.02, "area_p": 4e-4, "area_n": 3e-4, "dead_volume_p": 5e-6,
           "dead_volume_n": 5e-6, "F_c": 1.0, "F_v": 1.0, "heat_transfer": 0.0}
    data = {"robot": {"name": "coupled"}, "environment": {"gravity": [0, -9.81, 0]},
            "supplies": {"s": {"pressure": 6e5}},
            "bodies": {"l1": {"type": "point", "mass": 1.0, "com": [0.5, 0, 0]},
                       "l2": {"type": "point", "mass": 1.0, "com": [0.3, 0, 0]}},
            "joints": {"j1": {"type": "revolute", "parent": "ground", "child": "l1", "lower": -1.0, "upper": 1.0},
                       "j2": {"type": "revolute", "parent": "l1", "child": "l2", "origin": [0.5, 0, 0],
                              "lower": -1.0, "upper": 1.0}},
            "points": {"G1": {"body": "ground", "at": [*ground["G1"], 0]},
                       "G2": {"body": "ground", "at": [*ground["G2"], 0]},
                       "T1": {"body": "l2", "at": [*link2["T1"], 0]}, "T2": {"body": "l2", "at": [*link2["T2"], 0]}},
            "cylinders": {"a": {**cyl, "from": "G1", "to": "T1", "offset": offs[0]},
                          "b": {**cyl, "from": "G2", "to": "T2", "offset": offs[1]}},
            "valves": {f"v{c}": {"type": "5/3", "cylinder": c, "map_p": "m.csv", "map_n": "m.csv", "tau": 0.0}
                       for c in "ab"},
            "task": {"point": "T1", "coordinates": ["x", "y"]}}
    return R.validate(data, "coupled.toml")


Q0 = (0.2, 0.6)          # rad: the coupled arm's pose at mid-stroke (a bent elbow: a regular lever-arm matrix)


def test_coupled_loops_by_newton():
    """Refused by the closed form in one line; Newton's phi from the mid-stroke pose inverts the pistons to
    1e-12 m at 100 states, and its tree state gives finite actuator-coordinate terms with M_y symmetric
    positive definite."""
    r = _coupled_2r()
    with pytest.raises(K.KinematicsError) as e:
        K.actuated(r)
    assert str(e.value) == ("coupled.toml: cylinders a, b: each length depends on two or more joints no other "
                            "cylinder fixes; no closed form (robot_kinematics.newton_tree_coordinates solves it "
                            "from a guess)")
    assert newton_measure(r) < 1e-12


def newton_measure(r=None):
    """The largest |pistons(phi_newton(y)) - y| (m) over 100 states of the coupled arm; M_y symmetric positive
    definite and C_y, G_y finite at each."""
    r = r or _coupled_2r()
    phi = K.newton_tree_coordinates(r)
    k = K.tree(r)
    pist = ca.Function("p", [k.s], [k.pistons()])
    v = ca.SX.sym("v", 2)
    terms = ca.Function("t", [k.s, v], list(D.actuator_terms(k, v)))
    rng = np.random.default_rng(SEED + 6)
    worst = 0.0
    for y in rng.uniform(-0.0095, 0.0095, (100, 2)):
        q = np.array(phi(x0=Q0, p=y)["x"]).ravel()
        worst = max(worst, float(np.abs(np.array(pist(q)).ravel() - y).max()))
        My, Cy, Gy = (np.array(t) for t in terms(q, rng.uniform(-1, 1, 2)))
        assert np.all(np.isfinite(Cy)) and np.all(np.isfinite(Gy))
        assert np.allclose(My, My.T, rtol=1e-12, atol=0) and np.linalg.eigvalsh(My).min() > 0
    return worst


def _spatial():
    """A spatial 3-joint robot in no plane: a revolute joint about z, one about a skew axis behind an rpy turn,
    a prismatic cylinder joint along a tilted axis; rigid bodies with full inertia tensors (products of inertia)
    off their frames' origins, a point mass, gravity off every axis; task x, y, z, roll, pitch, yaw."""
    cyl = {"type": "joint", "joint": "j3", "stroke": 0.2, "offset": 0.05, "area_p": 4e-4, "area_n": 3e-4,
           "dead_volume_p": 5e-6, "dead_volume_n": 5e-6, "F_c": 1.0, "F_v": 1.0, "heat_transfer": 0.0}
    data = {"robot": {"name": "spatial"}, "environment": {"gravity": [0.5, -1.0, -9.7]},
            "supplies": {"s": {"pressure": 6e5}},
            "bodies": {"b1": {"type": "rigid", "mass": 1.2, "com": [0.05, 0.02, 0.1],
                              "inertia": [0.02, 0.03, 0.025, 0.002, -0.001, 0.003]},
                       "b2": {"type": "rigid", "mass": 0.8, "com": [0.1, 0.0, 0.02],
                              "inertia": [0.01, 0.012, 0.015, 0.001, 0.0005, -0.0008]},
                       "b3": {"type": "point", "mass": 0.5, "com": [0.0, 0.0, 0.05]}},
            "joints": {"j1": {"type": "revolute", "parent": "ground", "child": "b1", "origin": [0, 0, 0.1],
                              "rpy": [0, 0, 0.3]},
                       "j2": {"type": "revolute", "parent": "b1", "child": "b2", "origin": [0.1, 0, 0.3],
                              "rpy": [0.2, -0.4, 0.1], "axis": [0, 1, 0.2]},
                       "j3": {"type": "prismatic", "parent": "b2", "child": "b3", "origin": [0.2, 0.05, 0],
                              "rpy": [0, 0.5, 0], "axis": [1, 0, 0.3]}},
            "points": {"tip": {"body": "b3", "at": [0.02, -0.03, 0.04]}},
            "cylinders": {"c": cyl},
            "valves": {"v": {"type": "5/3", "cylinder": "c", "map_p": "m.csv", "map_n": "m.csv", "tau": 0.0}},
            "task": {"point": "tip", "coordinates": ["x", "y", "z", "roll", "pitch", "yaw"]}}
    return R.validate(data, "spatial.toml")


def sympy_tree(r):
    """Any tree of the file's kind by sympy.physics.mechanics, its own construction of the conventions: a
    joint frame ``orientnew('Body', [yaw, pitch, roll], 'ZYX')`` of its parent, the child by ``orientnew('Axis')``
    (revolute) or the same frame shifted along the axis (prismatic); bodies as ``RigidBody``/``Particle``;
    LagrangesMethod.  numpy functions of (q, qd): M, C qd, G, the task point's position, its body's ground
    rotation matrix."""
    import sympy as sp
    from sympy.physics import mechanics as me
    names = r.coordinates()
    q = me.dynamicsymbols(f"q0:{len(names)}")
    qd = [me.dynamicsymbols(f"q{i}", 1) for i in range(len(names))]
    N = me.ReferenceFrame("N")
    O = me.Point("O")
    O.set_vel(N, 0)
    frames, origins = {"ground": N}, {"ground": O}
    pending = list(names)
    while pending:
        for n in list(pending):
            j = r.joints[n]
            if j["parent"] not in frames:
                continue
            i = names.index(n)
            Pf, Po = frames[j["parent"]], origins[j["parent"]]
            roll, pitch, yaw = (sp.Float(v) for v in j["rpy"])
            Jf = Pf.orientnew(f"J_{n}", "Body", [yaw, pitch, roll], "ZYX")
            Jo = Po.locatenew(f"Jo_{n}", sum((sp.Float(v) * e for v, e in zip(j["origin"], (Pf.x, Pf.y, Pf.z),
                                                                                   strict=True)), me.Vector(0)))
            k = [sp.Float(v) for v in j["axis"]]
            norm = sp.sqrt(sum(v**2 for v in k))
            kv = (k[0] * Jf.x + k[1] * Jf.y + k[2] * Jf.z) / norm
            if j["type"] == "revolute":
                frames[j["child"]] = Jf.orientnew(f"F_{n}", "Axis", [q[i], kv])
                origins[j["child"]] = Jo
            else:
                frames[j["child"]] = Jf
                origins[j["child"]] = Jo.locatenew(f"C_{n}", (sp.Float(R.joint_offset(r, n)) + q[i]) * kv)
            pending.remove(n)
    g = sum((sp.Float(v) * e for v, e in zip(r.environment["gravity"], (N.x, N.y, N.z), strict=True)), me.Vector(0))
    bodies = []
    for bn, b in r.bodies.items():
        F, Oi = frames[bn], origins[bn]
        G = Oi.locatenew(f"G_{bn}", sum((sp.Float(v) * e for v, e in zip(b["com"], (F.x, F.y, F.z), strict=True)),
                                        me.Vector(0)))
        G.set_vel(N, G.pos_from(O).dt(N))
        if b["type"] == "rigid":
            Ixx, Iyy, Izz, Ixy, Ixz, Iyz = (sp.Float(v) for v in b["inertia"])
            body = me.RigidBody(bn, G, F, sp.Float(b["mass"]), (me.inertia(F, Ixx, Iyy, Izz, Ixy, Iyz, Ixz), G))
        else:
            body = me.Particle(bn, G, sp.Float(b["mass"]))
        body.potential_energy = -sp.Float(b["mass"]) * g.dot(G.pos_from(O))
        bodies.append(body)
    lm = me.LagrangesMethod(me.Lagrangian(N, *bodies), q)
    lm.form_lagranges_equations()
    Gq = -lm.forcing.subs({v: 0 for v in qd})
    Cq = -lm.forcing - Gq
    pt = r.points[r.task["point"]]
    F, Oi = frames[pt["body"]], origins[pt["body"]]
    tip = Oi.pos_from(O) + sum((sp.Float(v) * e for v, e in zip(pt["at"], (F.x, F.y, F.z), strict=True)),
                               me.Vector(0))
    qs, qds = sp.symbols(f"q0:{len(names)}"), sp.symbols(f"qd0:{len(names)}")
    sub = dict(zip(qd, qds, strict=True)) | dict(zip(q, qs, strict=True))
    exprs = [lm.mass_matrix, Cq, Gq, tip.to_matrix(N), N.dcm(F)]
    return sp.lambdify([qs, qds], [sp.Matrix(e).subs(sub) for e in exprs], "numpy")


def spatial_measure():
    r = _spatial()
    k = K.tree(r)
    sd = ca.SX.sym("sd", 3)
    Rb = k.poses[r.points["tip"]["body"]][0]
    f = ca.Function("f", [k.s, sd], [D.mass_matrix(k), D.coriolis(k, sd), D.gravity(k), k.task()[:3], ca.vec(Rb),
                                     k.task()[3:]])
    ref = sympy_tree(r)
    rng = np.random.default_rng(SEED + 7)
    Q = np.column_stack([rng.uniform(-3, 3, N_STATES), rng.uniform(-3, 3, N_STATES), rng.uniform(-0.1, 0.1, N_STATES)])
    Qd = rng.uniform(-2.0, 2.0, (N_STATES, 3))
    M, C, G, p, Rv, ang = _batch(f, Q, Qd)
    sym = [np.stack([np.array(ref(Q[i], Qd[i])[m], float) for i in range(N_STATES)]) for m in range(5)]
    Rref = sym[4].transpose(0, 2, 1).reshape(N_STATES, 9)              # vec: column-major, as CasADi's
    # the Z-Y-X angles rebuild the rotation: Rz(yaw) Ry(pitch) Rx(roll) = R
    Rang = np.stack([R.rpy_matrix(a).T.reshape(9) for a in ang])
    out = {n: compare(a, b, TOL_SYMPY) for n, (a, b) in {
        "M": (M, sym[0]), "C": (C, sym[1][:, :, 0]), "G": (G, sym[2][:, :, 0]), "task xyz": (p, sym[3][:, :, 0]),
        "R": (Rv, Rref), "R(rpy)": (Rang, Rref)}.items()}
    return out


def test_spatial_tree_equals_sympy_mechanics():
    """The rpy turns, skew axes, full inertia tensors and the Z-Y-X angles of a robot in no plane."""
    assert set(spatial_measure()) == {"M", "C", "G", "task xyz", "R", "R(rpy)"}


def test_every_frame_and_point_is_the_numpy_evaluators():
    """Every body frame and point of the four robots equals birthsim_models.robot's NumPy FKM (the
    validator's evaluator, separate code) at 100 states."""
    for r in (_load("birthsim"), _load("cylinder_1dof"), _load("arm_3link"), _spatial()):
        k = K.tree(r)
        names = r.coordinates()
        rng = np.random.default_rng(SEED + 8)
        ranges = np.array([R.joint_range(r, j) for j in names])
        Qn = rng.uniform(ranges[:, 0], ranges[:, 1], (100, len(names)))
        poses = R.body_poses(r, {j: Qn[:, i] for i, j in enumerate(names)}, 100)
        for b in r.bodies:
            f = ca.Function("f", [k.s], [ca.vec(k.poses[b][0]), k.poses[b][1]])
            Rv, t = _batch(f, Qn)
            compare(Rv, poses[b][0].transpose(0, 2, 1).reshape(100, 9), TOL_TODAY)
            compare(t, poses[b][1], TOL_TODAY)
        for pn in r.points:
            (pv,) = _batch(ca.Function("p", [k.s], [k.point(pn)]), Qn)
            compare(pv, R.point_position(r, pn, poses), TOL_TODAY)


def energy_measure():
    """10 s of the free arm (no actuation, no friction) from rest at a bent pose, DOP853 at rtol = atol =
    1e-13 on the compiled f(q, qd); drift = max |E(t) - E(0)| / max(max T, |E(0)|), the energy's scale."""
    from scipy.integrate import solve_ivp
    r = _load("arm_3link")
    k = K.tree(r)
    sd = ca.SX.sym("sd", 3)
    acc = ca.Function("acc", [k.s, sd], [D.forward_dynamics(k, sd, ca.SX.zeros(3))])
    en = ca.Function("en", [k.s, sd], [D.energy(k, sd), D.kinetic_energy(k, sd)])

    def rhs(_t, x):
        return np.concatenate([x[3:], np.array(acc(x[:3], x[3:])).ravel()])

    x0 = np.array([0.3, -0.5, 0.8, 0.0, 0.0, 0.0])
    sol = solve_ivp(rhs, (0.0, T_ENERGY), x0, method="DOP853", rtol=1e-13, atol=1e-13, dense_output=False,
                    t_eval=np.linspace(0.0, T_ENERGY, 2001))
    assert sol.success, sol.message
    E = np.array([[float(v) for v in en(x[:3], x[3:])] for x in sol.y.T])
    scale = max(E[:, 1].max(), abs(E[0, 0]))
    drift = float(np.abs(E[:, 0] - E[0, 0]).max() / scale)
    return {"drift": drift, "drift_per_E0": float(np.abs(E[:, 0] - E[0, 0]).max() / abs(E[0, 0])),
            "T_max": float(E[:, 1].max()), "E0": float(E[0, 0]), "nfev": int(sol.nfev)}


def test_arm_energy_is_conserved():
    res = energy_measure()
    assert res["T_max"] > 1.0                       # the arm swings: J of kinetic energy, not a resting arm
    assert res["drift"] < TOL_ENERGY and res["drift_per_E0"] < TOL_ENERGY, res


# ----------------------------------------------------------------------------- the 1-DOF bench
def test_bench_mass_is_the_moving_mass():
    r = _load("cylinder_1dof")
    m = r.bodies["carriage"]["mass"]
    for kin in (K.tree(r), K.actuated(r)):
        f = _funcs(kin)
        rng = np.random.default_rng(SEED + 3)
        Y, Yd = rng.uniform(-0.19, 0.19, (50, 1)), rng.uniform(-1, 1, (50, 1))
        task, J, L, JL, q, M, C, G, V = _batch(f, Y, Yd)
        np.testing.assert_array_equal(M.reshape(-1), m)
        np.testing.assert_array_equal(C, 0.0)
        np.testing.assert_array_equal(G, 0.0)
        np.testing.assert_allclose(task[:, 0], Y[:, 0] + 0.2, rtol=0, atol=1e-15)
        np.testing.assert_array_equal(J.reshape(-1), 1.0)
        np.testing.assert_array_equal(JL.reshape(-1), 1.0)
    Q = D.cylinder_forces(K.tree(r), ca.DM([7.0]))
    assert float(ca.evalf(Q)) == 7.0


# ----------------------------------------------------------------------------- Jacobians against differences
def fd_measure():
    out = {}
    for name in ("birthsim", "cylinder_1dof", "arm_3link"):
        r = _load(name)
        for kin in (K.tree(r), K.actuated(r)):
            n = kin.s.shape[0]
            f = ca.Function("f", [kin.s], [kin.task(), kin.lengths()])
            fJ = ca.Function("J", [kin.s], [kin.task_jacobian(), kin.length_jacobian()])
            rng = np.random.default_rng(SEED + 4)
            if kin.kind == "actuator":
                half = np.array([c["stroke"] / 2 for c in r.cylinders.values()])
                S = rng.uniform(-0.9 * half, 0.9 * half, (40, n))
                size = half
            else:                             # inside the joints' ranges, away from BirthSIM's singular theta1
                rng_ = np.array([R.joint_range(r, j) for j in kin.names])
                mid, w = rng_.mean(axis=1), 0.4 * (rng_[:, 1] - rng_[:, 0])
                if name == "birthsim":
                    mid, w = np.array([1.5, 0.0]), np.array([0.2, 0.18])
                S = rng.uniform(mid - w / 2, mid + w / 2, (40, n))
                size = np.minimum(1.0, (rng_[:, 1] - rng_[:, 0]) / 2)
            worst = 0.0
            for s in S:
                J = [np.array(x) for x in fJ(s)]
                num = [np.zeros_like(x) for x in J]
                for i in range(n):
                    h = FD_STEP * size[i]                # the coordinate's own scale: half its range
                    e = np.zeros(n)
                    e[i] = h
                    plus, minus = f(s + e), f(s - e)
                    for m in range(2):
                        num[m][:, i] = (np.array(plus[m]) - np.array(minus[m])).ravel() / (2 * h)
                for m in range(2):
                    scale = max(1.0, np.abs(J[m]).max())
                    worst = max(worst, float(np.abs(J[m] - num[m]).max() / scale))
            out[f"{name}/{kin.kind}"] = worst
    return out


def test_jacobians_against_central_differences():
    res = fd_measure()
    assert len(res) == 6
    for k, v in res.items():
        assert v < TOL_FD, (k, v)


# ----------------------------------------------------------------------------- structure
def test_planar_yaw_is_unwrapped_and_task_force_is_virtual_work():
    """The arm's yaw is q1 + q2 + q3 past pi (no atan2 wrap); J^T F of a task force equals the work of a point
    force and a moment (F . dp + tau_z dyaw)."""
    r = _load("arm_3link")
    k = K.tree(r)
    f = ca.Function("f", [k.s], [k.task()[2]])
    assert float(f([1.0, 1.0, 1.5])) == pytest.approx(3.5, abs=1e-15)
    F = ca.DM([3.0, -2.0, 0.5])
    Q1 = D.task_force(k, F)
    Q2 = D.point_force(k, "tip", ca.DM([3.0, -2.0, 0.0])) + ca.jacobian(k.task()[2], k.s).T * 0.5
    g = ca.Function("g", [k.s], [Q1 - Q2])
    assert np.abs(np.array(g([0.2, -0.4, 0.6]))).max() < 1e-15


def test_cylinders_must_match_the_joints_for_actuator_coordinates():
    data = robot_file.read(robot_file.resolve("arm_3link"))
    for v in ("p3", "n3"):
        del data["valves"][v]
    del data["cylinders"]["3"]
    for s in ("enc3",):
        del data["sensors"][s]
    r = R.validate(data, "robots/arm2.toml")
    with pytest.raises(K.KinematicsError) as e:
        K.actuated(r)
    assert str(e.value) == ("robots/arm2.toml: 2 cylinders for 3 joints (theta1, theta2, theta3): the piston "
                            "positions are coordinates only when they are as many as the joints")
    K.tree(r)                                        # the tree coordinates need no such match


def test_birthsim_branch_is_todays():
    """theta1 at mid-stroke: today's 1.523 rad (asin branch of eq. 2); the other assembly is 3.098 rad."""
    r = _load("birthsim")
    a = K.actuated(r)
    th = float(ca.Function("t", [a.s], [a.q[0]])([0.0, 0.0]))
    d3, d6, k1, g3 = (r.constants[n] for n in ("d3", "d6", "k1", "gamma3"))
    assert th == pytest.approx(g3 - math.asin((k1**2 - d3**2 - d6**2) / (2 * d3 * d6)), abs=1e-14)
    # the two closed-form solutions at mid-stroke: today's and its mirror pi + 2 gamma3 - theta1 (the same r4)
    q = ca.SX.sym("q", 2)
    both = ca.Function("b", [q], list(K._solve_joint(r, "1", "theta1", ca.DM(k1), q)))(ca.DM.zeros(2))
    vals = sorted(float(v) for v in both)
    assert vals == pytest.approx(sorted([th, math.pi + 2 * g3 - th]), abs=1e-12)
    assert abs(th) < abs(math.pi + 2 * g3 - th)             # nearer the middle (0) of theta1's [-pi, pi]


def test_birthsim_lever_arm_is_the_triangles():
    """In the tree coordinates (theta1, y2): d r4 / d theta1 = -d3 d6 cos(theta1 - gamma3) / r4 (from eq. 2's
    r4^2 = d3^2 + d6^2 - 2 d3 d6 sin(theta1 - gamma3)), d r4 / d y2 = 0, and cylinder 2's row is (0, 1)."""
    r = _load("birthsim")
    k = K.tree(r)
    f = ca.Function("f", [k.s], [k.length_jacobian(), k.lengths()])
    d3, d6, g3 = (r.constants[n] for n in ("d3", "d6", "gamma3"))
    for th, y2 in ((1.3, -0.1), (1.52, 0.0), (1.75, 0.15)):
        JL, Lv = (np.array(v) for v in f([th, y2]))
        r4 = math.sqrt(d3**2 + d6**2 - 2 * d3 * d6 * math.sin(th - g3))
        assert Lv[0, 0] == pytest.approx(r4, abs=1e-15)
        assert JL[0, 0] == pytest.approx(-d3 * d6 * math.cos(th - g3) / r4, abs=1e-15)
        assert JL[0, 1] == 0.0 and JL[1, 0] == 0.0 and JL[1, 1] == 1.0


if __name__ == "__main__":
    res, _ = birthsim_measure()
    for n, (ab, rel) in res.items():
        print(f"birthsim vs today   {n:5s} max abs {ab:.3g}  max rel {rel:.3g}")
    for n, (ab, rel) in arm_measure().items():
        print(f"arm vs sympy        {n:5s} max abs {ab:.3g}  max rel {rel:.3g}")
    for robot in ("arm_3link", "birthsim"):
        for n, (ab, rel) in actuator_measure(robot).items():
            print(f"{robot} y vs q mapped {n:5s} max abs {ab:.3g}  max rel {rel:.3g}")
    for robot in ("arm_3link", "birthsim"):
        for n, (ab, rel) in terms_measure(robot).items():
            print(f"{robot} actuator_terms vs derived in y {n:2s} max abs {ab:.3g}  max rel {rel:.3g}")
    print(f"coupled 2R arm, Newton's phi: max |pistons(phi(y)) - y| = {newton_measure():.3g} m")
    print("arm energy over 10 s:", energy_measure())
    for n, (ab, rel) in spatial_measure().items():
        print(f"spatial vs sympy    {n:8s} max abs {ab:.3g}  max rel {rel:.3g}")
    for n, v in fd_measure().items():
        print(f"jacobian vs central differences {n:22s} max rel {v:.3g}")
