"""Robot files (issue 24, section 1): the schema, the restricted expressions, the validation, the shipped files.

- the restricted parser evaluates arithmetic and refuses everything else (attributes, imports, lambdas,
  comprehensions, huge exponents, names off the lists), without ``eval``;
- ``robots/birthsim.toml`` holds every number of ``models/params.py`` that describes the robot (the
  mapping :data:`BIRTHSIM_PARAMS`, the seed of the name table of issue 24 section 3), and its geometry
  (points, joint tree) gives today's forward kinematics, passive angle and cylinder lengths at 400 poses
  (the NumPy evaluator of ``birthsim_models.robot``: a check, not the generator);
- the reach of a cylinder between points against its closed form, and a stroke it cannot reach refused;
- each kind of bad file refused in one line naming the file, the key, the value and the bound;
- ``docs/robots.md`` is what ``python -m birthsim_codegen.robot_file --doc`` prints;
- ``robots/cylinder_1dof.toml`` validates.
"""
from __future__ import annotations

import builtins
import copy
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from birthsim_codegen import robot_file
from birthsim_models import params
from birthsim_models import robot as R

REPO = Path(__file__).resolve().parent.parent
BIRTHSIM = REPO / "robots" / "birthsim.toml"


# ----------------------------------------------------------------------------- expressions
@pytest.mark.parametrize("text, value", [
    ("1", 1.0), ("-2.5e-3", -2.5e-3), ("0.5*pi", 0.5 * math.pi), ("2**3", 8.0), ("(1+2)*3/4", 2.25),
    ("sqrt(2)", math.sqrt(2)), ("atan2(1, 2)", math.atan2(1, 2)), ("d*cos(g)", 0.644 * math.cos(0.7401)),
    ("-d**2", -0.644**2), ("1e-6 / sqrt(12)", 1e-6 / math.sqrt(12)), ("2**-0.5", 2**-0.5),
])
def test_expressions(text, value):
    assert R.expression(text, {"d": 0.644, "g": 0.7401}) == pytest.approx(value, rel=1e-15)


INJECTIONS = [
    "__import__('os').system('true')", "().__class__.__bases__", "open('/etc/passwd')", "os.getcwd()",
    "lambda: 1", "(lambda x: x)(1)", "[x for x in (1, 2)]", "{x for x in (1,)}", "(x for x in (1,))",
    "9**9**9", "10**1000", "2**65", "1e308*10", "1/0", "sqrt(-1)", "asin(2)", "(-8)**(1/3)",
    "eval('1')", "exec('1')", "getattr(1, 'real')", "sin.__call__(1)", "pi.real", "(1, 2)[0]", "1, 2",
    "1 if 1 else 2", "1 < 2", "not 1", "1 and 2", "True", "'a'", "b'a'", "1j", "f'{1}'", "(y := 2)",
    "sin(*[1])", "atan2(y=1, x=2)", "x", "nan", "inf", "__builtins__", "1 +", "", "1" * 201, "1 @ 2",
    "1 // 2", "1 % 2", "~1", "{'a': 1}",
]


@pytest.mark.parametrize("text", INJECTIONS)
def test_expressions_refuse_anything_else(text, monkeypatch):
    """Refused in one line, and nothing is handed to eval or exec (patched to fail the test; ast.parse compiles
    to a syntax tree only)."""
    def forbidden(*a, **k):
        raise AssertionError("the parser must not call eval or exec")
    for name in ("eval", "exec"):
        monkeypatch.setattr(builtins, name, forbidden)
    with pytest.raises(R.ExpressionError) as e:
        R.expression(text, {})
    assert "\n" not in str(e.value)


def test_expression_nodes_are_an_explicit_list():
    import ast
    allowed = set(R.EXPRESSION_NODES)
    assert ast.Attribute not in allowed and ast.Lambda not in allowed and ast.Subscript not in allowed
    assert ast.ListComp not in allowed and ast.Starred not in allowed and ast.keyword not in allowed


# ----------------------------------------------------------------------------- the shipped files
@pytest.fixture(scope="module")
def birthsim():
    return robot_file.load("birthsim")


# robot-file value -> parameter of models/params.py (issue 24 section 3's table of names starts here)
BIRTHSIM_PARAMS = {
    "M": lambda r: r.bodies["effector"]["mass"], "g": lambda r: -r.environment["gravity"][1],
    "P_atm": lambda r: r.environment["P_atm"], "T_env": lambda r: r.environment["T_env"],
    "r": lambda r: r.environment["r"], "gamma": lambda r: r.environment["gamma"],
    "T_s": lambda r: r.supplies["main"]["temperature"],
    "d3": lambda r: r.constants["d3"], "d6": lambda r: r.constants["d6"], "gamma3": lambda r: r.constants["gamma3"],
    "D_bore": lambda r: r.cylinders["1"]["bore"],
    "rod_perim1": lambda r: math.pi * r.cylinders["1"]["rod"], "rod_perim2": lambda r: 4 * r.cylinders["2"]["rod"],
    "v_s": lambda r: r.cylinders["1"]["v_s"], "sigma0": lambda r: r.cylinders["1"]["sigma0"],
    "sigma1": lambda r: r.cylinders["1"]["sigma1"], "v_sgn": lambda r: r.cylinders["1"]["v_sgn"],
    "k_stop": lambda r: r.cylinders["1"]["k_stop"], "b_stop": lambda r: r.cylinders["1"]["b_stop"],
    "h": lambda r: r.cylinders["1"]["heat_transfer"], "tau_valve": lambda r: r.valves["p1"]["tau"],
    "friction_lugre": lambda r: float(r.cylinders["1"]["friction"] == "lugre"),
    **{f"{k}{i}": (lambda r, k=k, i=i, f=f: r.cylinders[i][f]) for i in ("1", "2") for k, f in (
        ("F_c", "F_c"), ("F_v", "F_v"), ("F_s", "F_s"), ("S_p", "area_p"), ("S_n", "area_n"),
        ("l", "stroke"), ("k", "offset"))},
    **{f"V0_{c}{i}": (lambda r, c=c, i=i: r.cylinders[i][f"dead_volume_{c}"]) for i in ("1", "2") for c in "pn"},
}
# the robot-level numbers of the table that the file does not hold: the controllers' and the studies'
NOT_THE_ROBOTS = {"valve_gain"} | {n for n in params.NAMES if n.startswith("ctl_") or n[:1] in ("C", "K")}


def test_birthsim_file_holds_the_parameter_table(birthsim):
    p = params.as_dict(params.defaults())
    for name, get in BIRTHSIM_PARAMS.items():
        assert get(birthsim) == pytest.approx(p[name], rel=1e-15, abs=0), name
    assert set(p) - set(BIRTHSIM_PARAMS) <= NOT_THE_ROBOTS, set(p) - set(BIRTHSIM_PARAMS) - NOT_THE_ROBOTS
    # the same for both cylinders where the table has one number, and for the four valves
    for k in ("v_s", "sigma0", "sigma1", "v_sgn", "k_stop", "b_stop", "heat_transfer", "friction"):
        assert birthsim.cylinders["1"][k] == birthsim.cylinders["2"][k], k
    assert {v["tau"] for v in birthsim.valves.values()} == {p["tau_valve"]}
    P_s = next(q.default for q in params.VALVE_SYNTH if q.name == "P_s")
    assert birthsim.supplies["main"]["pressure"] == P_s


def test_birthsim_geometry_is_todays_kinematics(birthsim):
    """At 400 poses (y1, y2) inside the strokes: the file's tree at today's passive angle theta1 (eq. 2) and
    y2 puts O2 at today's FKM (eqs. 3, 10) and gives cylinder 1 today's length r4 = y1 + k1; the angle
    inverted from the file's |AB| is today's theta1."""
    import casadi as ca

    from birthsim_models import kinematics as kin
    from birthsim_models._sym import ParamView
    p = params.defaults()
    q = ca.SX.sym("q", 2)
    P = ParamView(ca.DM(p))
    fkm = ca.Function("fkm", [q], [kin.fkm(q, P)])
    theta = ca.Function("theta", [q], [ca.vertcat(*kin.passive_joints(q, P))])
    rng = np.random.default_rng(24)
    l1, l2 = birthsim.cylinders["1"]["stroke"], birthsim.cylinders["2"]["stroke"]
    Q = np.column_stack([rng.uniform(-l1 / 2, l1 / 2, 400), rng.uniform(-l2 / 2, l2 / 2, 400)])
    pos = np.array(fkm.map(400)(Q.T)).T
    th1 = np.array(theta.map(400)(Q.T)).T[:, 0]
    poses = R.body_poses(birthsim, {"theta1": th1, "r2": Q[:, 1]}, 400)
    O2 = R.point_position(birthsim, "O2", poses)
    AB = np.linalg.norm(R.point_position(birthsim, "A", poses) - R.point_position(birthsim, "B", poses), axis=1)
    np.testing.assert_allclose(O2[:, :2], pos, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(O2[:, 2], 0.0)
    np.testing.assert_allclose(AB, Q[:, 0] + birthsim.cylinders["1"]["offset"], rtol=0, atol=1e-12)
    # the chain closes the other way too: theta1 from the file's cylinder length (bisection on |AB|, which
    # falls as theta1 grows over the stroke's range of angles) is today's passive angle
    lo, hi = np.full(400, 1.0), np.full(400, 2.0)
    for _ in range(60):
        mid = (lo + hi) / 2
        d = np.linalg.norm(np.diff([R.point_position(birthsim, n, R.body_poses(birthsim, {"theta1": mid}, 400))
                                    for n in ("A", "B")], axis=0)[0], axis=1)
        longer = d > Q[:, 0] + birthsim.cylinders["1"]["offset"]
        lo, hi = np.where(longer, mid, lo), np.where(longer, hi, mid)
    np.testing.assert_allclose((lo + hi) / 2, th1, rtol=0, atol=1e-12)


def test_birthsim_reach_is_the_triangles(birthsim):
    """theta1 without limits of its own ([-pi, pi]): |AB| spans |d3 - d6| to d3 + d6 (law of cosines)."""
    d3, d6 = birthsim.constants["d3"], birthsim.constants["d6"]
    lo, hi = R.reach(birthsim, "1")
    assert lo == pytest.approx(abs(d3 - d6), abs=1e-9) and hi == pytest.approx(d3 + d6, abs=1e-9)


def test_reach_over_two_joints():
    """A point on the second link of a planar 2R arm (links 0.5, 0.3 m) from a ground point at the base:
    with both joints over [-pi, pi] the distance spans [0.2, 0.8] m; with the elbow in [0, pi/2],
    [sqrt(0.5^2 + 0.3^2), 0.8]."""
    data = _arm(-math.pi, math.pi)
    lo, hi = R.reach(R.validate(data, "arm.toml"), "c")
    assert lo == pytest.approx(0.2, abs=1e-9) and hi == pytest.approx(0.8, abs=1e-9)
    data = _arm(0.0, math.pi / 2, offset=0.7)
    lo, hi = R.reach(R.validate(data, "arm.toml"), "c")
    assert lo == pytest.approx(math.hypot(0.5, 0.3), abs=1e-9) and hi == pytest.approx(0.8, abs=1e-9)


def _arm(elbow_lo, elbow_hi, stroke=0.2, offset=0.6):
    cyl = {"type": "points", "from": "base", "to": "tip", "stroke": stroke, "offset": offset, "area_p": 4e-4,
           "area_n": 3e-4, "dead_volume_p": 5e-6, "dead_volume_n": 5e-6, "F_c": 1.0, "F_v": 1.0,
           "heat_transfer": 0.0}
    return {"robot": {"name": "arm"}, "environment": {"gravity": [0, -9.81, 0]}, "supplies": {"s": {"pressure": 6e5}},
            "bodies": {"l1": {"type": "point", "mass": 1.0}, "l2": {"type": "point", "mass": 1.0}},
            "joints": {"j1": {"type": "revolute", "parent": "ground", "child": "l1"},
                       "j2": {"type": "revolute", "parent": "l1", "child": "l2", "origin": [0.5, 0, 0],
                              "lower": elbow_lo, "upper": elbow_hi}},
            "points": {"base": {"body": "ground", "at": [0, 0, 0]}, "tip": {"body": "l2", "at": [0.3, 0, 0]}},
            "cylinders": {"c": cyl},
            "valves": {"v": {"type": "5/3", "cylinder": "c", "map_p": "m.csv", "map_n": "m.csv", "tau": 0.0}},
            "task": {"point": "tip", "coordinates": ["x", "y"]}}


def test_cylinder_1dof_validates():
    r = robot_file.load("cylinder_1dof")
    assert r.coordinates() == ["x"] and r.task["coordinates"] == ("x",)
    assert r.cylinders["1"]["type"] == "joint" and R.joint_range(r, "x") == (-0.2, 0.2)
    assert r.sensors["encoder"]["noise"] == pytest.approx(1e-6 / math.sqrt(12), rel=1e-15)
    poses = R.body_poses(r, {"x": np.array([-0.2, 0.0, 0.2])}, 3)
    np.testing.assert_allclose(R.point_position(r, "load", poses)[:, 0], [0.0, 0.2, 0.4], atol=1e-15)
    assert np.dot(r.environment["gravity"], [1, 0, 0]) == 0          # horizontal


def test_robots_doc_is_current():
    out = subprocess.run([sys.executable, "-m", "birthsim_codegen.robot_file", "--doc"], capture_output=True,
                         text=True, timeout=60, cwd=REPO)
    assert out.returncode == 0, out.stderr
    committed = (REPO / "docs" / "robots.md").read_text()
    assert committed == out.stdout == R.render_doc(), \
        "run: python -m birthsim_codegen.robot_file --doc > docs/robots.md"
    for s in R.SECTIONS:                        # every key is in it, with its unit
        for k in s.keys:
            assert f"| `{k.name}` |" in committed


def test_check_command_line(tmp_path):
    ok = subprocess.run([sys.executable, "-m", "birthsim_codegen.robot_file", "--check", "birthsim",
                         "robots/cylinder_1dof.toml"], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert ok.returncode == 0 and len(ok.stdout.splitlines()) == 2, ok.stdout + ok.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text(BIRTHSIM.read_text().replace("mass = 2.0", "mass = -2.0"))
    out = subprocess.run([sys.executable, "-m", "birthsim_codegen.robot_file", "--check", str(bad)],
                         capture_output=True, text=True, timeout=60, cwd=REPO)
    assert out.returncode == 1 and out.stdout.strip() == \
        f"{bad}: bodies.effector.mass = -2 kg is outside its bounds [0, 10000] kg"


# ----------------------------------------------------------------------------- bad files
def _data():
    return robot_file.read(BIRTHSIM)


def _set(d, path, value):
    keys = path.split(".")
    for k in keys[:-1]:
        d = d[k]
    if value is DELETE:
        del d[keys[-1]]
    else:
        d[keys[-1]] = value


DELETE = object()
# (what is changed, new value, fragments of the one-line message after "FILE: ")
BAD = [
    ("colour", {"a": 1}, "colour = a table refused: unknown section"),
    ("bodies.effector.colour", "red", "bodies.effector.colour = 'red' refused: unknown key"),
    ("bodies.effector.inertia", [1, 1, 1, 0, 0, 0], "bodies.effector.inertia = [1, 1, 1, 0, 0, 0] refused: unknown "
     "key, belongs to type 'rigid', not 'point'"),
    ("cylinders.1.stroke", DELETE, "cylinders.1.stroke is missing"),
    ("joints.theta1.type", DELETE, "joints.theta1.type is missing"),
    ("task", DELETE, "[task] is missing"),
    ("bodies.effector.mass", -2.0, "bodies.effector.mass = -2 kg is outside its bounds [0, 10000] kg"),
    ("cylinders.1.dead_volume_p", -5e-6, "cylinders.1.dead_volume_p = -5e-06 m^3 is outside its bounds"),
    ("cylinders.2.F_c", math.nan, "cylinders.2.F_c: nan is not finite"),
    ("supplies.main.pressure", math.inf, "supplies.main.pressure: inf is not finite"),
    ("bodies.effector.mass", "-2*1", "bodies.effector.mass = -2 kg is outside its bounds [0, 10000] kg (the "
     "expression '-2*1')"),
    ("bodies.effector.mass", "heavy", "bodies.effector.mass: 'heavy': unknown name 'heavy'"),
    ("bodies.effector.mass", "__import__('os')", "bodies.effector.mass: \"__import__('os')\": function '__import__' "
     "is not one of"),
    ("bodies.effector.mass", True, "bodies.effector.mass = True is not a number (kg)"),
    ("points.A.at", [1.0, 2.0], "points.A.at = [1.0, 2.0] must be a list of 3 numbers (m)"),
    ("cylinders.1.from", "Z", "cylinders.1.from = 'Z' names no entry of [points] (known: A, B, O2)"),
    ("joints.theta1.parent", "effector", "bodies.link1 = 'link1' refused: the joint tree does not connect it to "
     "'ground' (its chain of parent joints is a loop)"),
    ("joints.theta1", DELETE, "bodies.link1 = 'link1' refused: the joint tree does not connect it to 'ground' (its "
     "chain of parent joints ends at 'link1', which no joint connects)"),
    ("joints.theta1.lower", 1.4, None),          # with upper 1.6 below: the reach
    ("cylinders.1.stroke", 1.2, "cylinders.1.stroke = 1.2 refused: its lengths offset -/+ stroke/2 = [-0.143, "
     "1.057] m are outside the distances its points 'A', 'B' reach over the joints' ranges, [0.1665, 1.1215] m"),
    ("cylinders.1.area_n", 5e-4, "cylinders.1.area_n = 0.0005 must be below area_p = 0.000491 m^2"),
    ("cylinders.1.area_p", 5.2e-4, "cylinders.1.area_p = 0.00052 is more than 1 % from 0.0004909 m^2"),
    ("cylinders.1.friction", "lugre2", "cylinders.1.friction = 'lugre2' is not one of 'eq9', 'lugre'"),
    ("valves.n2", DELETE, "cylinders.2 = '2' refused: chamber n has no valve"),
    ("valves.p2.cylinder", "1", "valves.p2.cylinder = '1' refused: chamber p is already fed by valves.p1"),
    ("task.coordinates", ["x", "w"], "task.coordinates = 'w' is not a task coordinate"),
    ("constants.pi", 3.0, "constants.pi = 3 refused: a constant's name"),
    ("robot.name", "bird sim", "robot.name = 'bird sim' refused: an identifier"),
    ("joints.r2.offset", 0.1, "joints.r2.offset = 0.1 refused: cylinders.2 is this joint"),
]


@pytest.mark.parametrize("path, value, message", BAD, ids=[f"{b[0]}={b[1]!r}"[:60] for b in BAD])
def test_bad_files_refused_in_one_line(path, value, message):
    data = _data()
    _set(data, path, value)
    if path == "joints.theta1.lower":
        _set(data, "joints.theta1.upper", 1.6)
        message = ("cylinders.1.stroke = 0.2 refused: its lengths offset -/+ stroke/2 = [0.357, 0.557] m are outside "
                   "the distances its points 'A', 'B' reach over the joints' ranges")
    with pytest.raises(R.RobotFileError) as e:
        R.validate(data, "robots/x.toml")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("robots/x.toml: "), msg
    assert message in msg, msg


def test_rigid_body_inertia_checked():
    data = _data()
    data["bodies"]["effector"] = {"type": "rigid", "mass": 2.0, "inertia": [1.0, 1.0, 3.0, 0.0, 0.0, 0.0]}
    with pytest.raises(R.RobotFileError, match=r"bodies.effector.inertia = \[1.0, 1.0, 3.0, 0.0, 0.0, 0.0\] "
                                               r"refused: the principal moments 1, 1, 3 kg m\^2 break the triangle"):
        R.validate(data, "x.toml")
    data["bodies"]["effector"]["inertia"] = [1.0, 1.0, 1.0, 2.0, 0.0, 0.0]
    with pytest.raises(R.RobotFileError, match="refused: not positive semi-definite"):
        R.validate(data, "x.toml")
    data["bodies"]["effector"]["inertia"] = [0.01, 0.02, 0.025, 0.001, 0.0, 0.0]
    assert R.validate(data, "x.toml").bodies["effector"]["inertia"][2] == 0.025


def test_lugre_needs_its_parameters():
    data = _data()
    data["cylinders"]["1"]["friction"] = "lugre"
    del data["cylinders"]["1"]["sigma0"]
    with pytest.raises(R.RobotFileError, match=r"cylinders.1.sigma0 is missing: required with friction"):
        R.validate(data, "x.toml")


def _map(path: Path, P_hi: float):
    from birthsim_codegen import valve_map
    U, P, Q = valve_map.read(valve_map.DEFAULT_MAP)
    keep = P <= P_hi
    valve_map.write(path, U, P[keep], Q[keep], ["test map: the default map's rows up to P_hi"])


def test_valve_map_must_reach_the_supply(tmp_path):
    """A map whose rows end below the supply pressure is refused, naming the valve, the map and both pressures;
    so is a supply above the shipped map's 7 bar."""
    text = BIRTHSIM.read_text()
    _map(tmp_path / "short.csv", 5e5)
    f = tmp_path / "short.toml"
    f.write_text(text.replace('map = "../data/valve/mpye5_m5_010b_synthetic.csv"', 'map = "short.csv"', 1)
                 .replace("../data/valve/", str(REPO / "data" / "valve") + "/"))
    with pytest.raises(R.RobotFileError) as e:
        robot_file.load(f)
    assert str(e.value) == (f"{f}: valves.p1.map = 'short.csv' refused: its pressure rows end at 500000 Pa, below "
                            f"the supply pressure 700000 Pa of supplies.main")
    g = tmp_path / "high.toml"
    g.write_text(text.replace("pressure = 7.0e5", "pressure = 8.0e5").replace("../data/valve/",
                                                                             str(REPO / "data" / "valve") + "/"))
    with pytest.raises(R.RobotFileError, match=r"valves.p1.map = '.*' refused: its pressure rows end at 700000 Pa, "
                                               r"below the supply pressure 800000 Pa"):
        robot_file.load(g)
    h = tmp_path / "missing.toml"
    h.write_text(text)                                  # ../data/valve/ relative to tmp_path: no such map
    with pytest.raises(R.RobotFileError, match=r"valves.p1.map = '../data/valve/mpye5_m5_010b_synthetic.csv': .*"
                                               r"cannot read valve map"):
        robot_file.load(h)


def test_unreadable_files(tmp_path):
    for content, fragment in ((b"[robot\n", "not TOML"), (b"\xff\xfe", "must be UTF-8 text"),
                              (b"#" * (robot_file.ROBOT_FILE_MAX + 1), "above the cap")):
        f = tmp_path / "f.toml"
        f.write_bytes(content)
        with pytest.raises(R.RobotFileError, match=fragment):
            robot_file.load(f)
    with pytest.raises(R.RobotFileError, match="must be a regular file"):
        robot_file.load(tmp_path)
    with pytest.raises(R.RobotFileError, match="cannot read robot file"):
        robot_file.load("no_such_robot")


def test_a_file_is_not_modified_by_validation():
    data = _data()
    before = copy.deepcopy(data)
    R.validate(data, "x.toml")
    assert data == before


def test_schema_and_reader_need_no_symbolic_tools():
    """The runtime will read robot files (birthsim.load(robot=...)): the schema and the reader import with CasADi
    and SymPy unimportable."""
    code = ("import sys; sys.modules['casadi'] = None; sys.modules['sympy'] = None\n"
            "from birthsim_codegen import robot_file; print(robot_file.load('birthsim').name)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert out.returncode == 0 and out.stdout.strip() == "birthsim", out.stderr
