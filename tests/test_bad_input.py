"""Acceptance 5: bad input is refused with an error that names what is wrong.

Parameters (vector, overrides, TOML files), scenario files and their ``--set`` overrides
(one error format: where, the key, the value, the bound and its unit), infeasible stiffness
requests (eq. 64), positions outside the workspace, stale generated code, malformed calls of
a library function, malformed valve-map files.
"""
from __future__ import annotations

import json
import math
import re
import shutil

import numpy as np
import pytest

import birthsim
import birthsim.feasibility
import birthsim.workspace
from birthsim import run as run_cli, scenario, sweep as sweep_cli
from birthsim.errors import InfeasibleGainsError, ScenarioError, WorkspaceError
from birthsim.loader import StaleLibraryError
from birthsim_codegen import valve_map
from birthsim_models import params
from birthsim_models.params import ParameterError

from conftest import MANIFEST, paper_geometry

P0 = params.as_dict(params.defaults())


# ----------------------------------------------------------------------------- parameters

@pytest.mark.parametrize("overrides, named", [
    ({"bogus": 1.0}, "bogus"),                   # unknown name
    ({"M": 1e3}, "M"),                           # above its bound (50 kg)
    ({"M": -1.0}, "M"),                          # below its bound
    ({"h": math.nan}, "h"),                      # NaN
    ({"P_atm": math.inf}, "P_atm"),              # not finite
    ({"d3": "long"}, "d3"),                      # not a number
    ({"C3": None}, "C3"),
    ({"M": True}, "M"),                          # a boolean is not a number either
    ({"S_n1": 5e-4}, "S_n1"),                    # in bounds, but not smaller than S_p1 (rod side)
    ({"S_n2": 4.91e-4}, "S_n2"),                 # equal to S_p2: no rod
], ids=["unknown", "above", "below", "nan", "inf", "text", "none", "boolean", "S_n_not_below_S_p", "S_n_equal_S_p"])
def test_pack_refuses_a_bad_parameter_naming_it(overrides, named):
    with pytest.raises(ParameterError, match=rf"\b{re.escape(named)}\b"):
        params.pack(overrides)


@pytest.mark.parametrize("name, value", [("F_v2", math.nan), ("gamma", 0.5), ("k_stop", -1.0), ("l1", math.inf)])
def test_validate_refuses_a_bad_entry_naming_it(name, value):
    p = params.defaults()
    p[params.INDEX[name]] = value
    with pytest.raises(ParameterError, match=rf"'{re.escape(name)}'"):
        params.validate(p)


@pytest.mark.parametrize("size", [params.N_PARAMS - 1, params.N_PARAMS + 1])
def test_validate_refuses_a_vector_of_the_wrong_length(size):
    with pytest.raises(ParameterError, match=str(size)):
        params.validate(np.ones(size))


def test_load_toml_accepts_a_good_file(tmp_path):
    f = tmp_path / "ok.toml"
    f.write_text("[params]\nM = 2.5\nh = 10\n")
    p = params.load_toml(f)
    assert p[params.INDEX["M"]] == 2.5 and p[params.INDEX["h"]] == 10.0


@pytest.mark.parametrize("text, named", [
    ("[params]\nMass = 2.5\n", "Mass"),                   # unknown key
    ("[params]\nM = 1e9\n", "M"),                         # out of bounds
    ("[params]\nM = nan\n", "M"),                         # NaN (TOML allows it)
    ("[params]\nM = [1.0, 2.0]\n", "M"),                  # an array
    ("[params.M]\nvalue = 2.0\n", "M"),                   # a table
    ("[params]\nM = \"2.5\"\n", "M"),                     # a string, even one that reads as a number
    ("[params]\nM = true\n", "M"),                        # a boolean
    ("M = 3.0\n[params]\nF_c1 = 10.0\n", "M"),            # a key outside [params] would be dropped silently
], ids=["unknown_key", "out_of_bounds", "nan", "array", "table", "string", "boolean", "key_outside_params"])
def test_load_toml_refuses_a_malformed_file_naming_the_key(tmp_path, text, named):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ParameterError, match=rf"\b{re.escape(named)}\b"):
        p = params.load_toml(f)
        print("accepted: M =", params.as_dict(p)["M"], "F_c1 =", params.as_dict(p)["F_c1"])


@pytest.mark.parametrize("text, line", [("[params]\nM = 2.0\nM = 3.0\n", 3),    # duplicate key
                                        ("[params]\nM =\n", 2),                 # no value
                                        ("[params\nM = 2.0\n", 1)],             # unclosed table header
                         ids=["duplicate", "no_value", "unclosed_header"])
def test_load_toml_refuses_invalid_toml_naming_the_line(tmp_path, text, line):
    """A TOML syntax error: the parser names the line (the key may not be parseable)."""
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ParameterError, match=rf"{re.escape(str(f))}: cannot read .*line {line}\b"):
        params.load_toml(f)


# ----------------------------------------------------------------------------- scenarios

# One bound violation per table kind (and per variant), as a --set on the scenario that has the
# table; the message is the same whether the value comes from the file or from --set.
SCENARIO_BOUNDS = [
    ("disturbance", "scenario.duration", "-1", "scenario.duration = -1 s is outside (0, 3600] s"),
    ("disturbance", "scenario.dt_plant", "1e-2", "scenario.dt_plant = 0.01 s is outside [1e-06, 0.001] s"),
    ("disturbance", "initial.P", "0", "initial.P = 0 Pa is outside (0, 2e+06] Pa"),
    ("disturbance", "reference.x", "3", "reference.x = 3 m is outside [-1, 1] m"),
    ("tracking", "reference.vx", "5", "reference.vx = 5 m/s is outside [-1, 1] m/s"),
    ("circle", "reference.radius", "-0.04", "reference.radius = -0.04 m is outside [0, 0.5] m"),
    ("circle", "kpneu.K1", "1e6", "kpneu.K1 = 1e+06 N/m is outside (0, 30000] N/m"),
    ("tracking", "kpneu.tau", "0", "kpneu.tau = 0 s is outside (0, 60] s"),
    ("tracking", "kpneu.K1_range", "[2000.0, 5e4]", "kpneu.K1_range[1] = 50000 N/m is outside (0, 30000] N/m"),
    ("tracking", "schedule.B_cl1", "-300", "schedule.B_cl1 = -300 N s/m is outside [0, 100000] N s/m"),
    ("disturbance", "schedule.K_cl", "[1500.0, 2e6, 3000.0, 1500.0, 2250.0, 3000.0]",
     "schedule.K_cl[1] = 2e+06 N/m is outside [0, 1e+06] N/m"),
    ("disturbance", "force.F_x", "-2000", "force.F_x = -2000 N is outside [-500, 500] N"),
    ("disturbance", "force.n_periods", "-1", "force.n_periods = -1 is outside [0, 1000]"),
    ("disturbance", "params.M", "1e3", "params.M = 1000 kg is outside [0.05, 50] kg"),
    ("disturbance", "ctl_params.C3", "0", "ctl_params.C3 = 0 1/s is outside [0.001, 100000] 1/s"),
]


@pytest.mark.parametrize("name, key, value, message", SCENARIO_BOUNDS, ids=[b[1] for b in SCENARIO_BOUNDS])
def test_scenario_bound_same_message_from_file_and_set(tmp_path, name, key, value, message):
    with pytest.raises(ScenarioError) as from_set:
        scenario.load(name, [f"{key}={value}"])
    assert str(from_set.value) == f"--set: {message}"
    table, k = key.split(".")
    text = scenario.SCENARIO_DIR.joinpath(f"{name}.toml").read_text()
    f = tmp_path / f"{name}.toml"                   # the file with the key replaced (or added)
    lines, out, inside = text.splitlines(), [], None
    for line in lines:
        if line.startswith("["):
            inside = line.split("]")[0][1:]
            out.append(line)
            if inside == table:
                out.append(f"{k} = {value}")
            continue
        if inside == table and line.split("=")[0].strip() == k:
            continue
        out.append(line)
    if f"[{table}]" not in text:
        out += [f"[{table}]", f"{k} = {value}"]
    f.write_text("\n".join(out) + "\n")
    with pytest.raises(ScenarioError) as from_file:
        scenario.load(f)
    assert str(from_file.value) == f"{f}: {message}"


@pytest.mark.parametrize("sets, message", [
    (["durtion=20"], "--set: unknown key 'durtion' in [scenario]; known: description, dt_control, dt_plant, duration, "
                     "name, section, seed, settle"),
    (["reference.radius=0.1"], "--set: unknown key 'radius' in [reference] (type = 'constant'); known: x, y, type"),
    (["reference.type=circle"], "disturbance.toml: unknown key 'x' in [reference] (type = 'circle', set by --set); "
                                "known: omega, radius, xc, yc, type"),
    (["force.type=pulses"], "--set: force.type = 'pulses' is not one of: none, plateaus"),
    (["kpneu.hold=4"], "--set: unknown key 'hold' in [kpneu] (type = 'constant'); known: K1, K2, type"),
    (["shape.x=1"], "--set: unknown key 'shape' in [scenario]; known: "),
    (["params.Mass=2"], "--set: unknown key 'Mass' in [params]; known: M, g, F_c1,"),
    (["duration='20'"], "--set: scenario.duration = '20' is not a number (s)"),
    (["duration=twenty"], "--set: scenario.duration = 'twenty' is not a number (s)"),
    (["seed=1.5"], "--set: scenario.seed = 1.5 is not an integer"),
    (["force.n_periods=true"], "--set: force.n_periods = True is not an integer"),
    (["force.F_x=nan"], "--set: force.F_x = nan is not finite"),
    (["initial.T=inf"], "--set: initial.T = inf is not finite"),
    (["schedule.K_cl=true"], "--set: schedule.K_cl = True is not a list of numbers"),   # a number fills the periods
    (["schedule.B_cl1=[250.0]"], "--set: schedule.B_cl1 has 1 entry; expected 6, one per period as schedule.K_cl "
                                 "and schedule.B_cl2"),
    (["settle=60"], "--set: scenario.settle = 60 s must be below scenario.duration = 60 s"),
    (["force.x_on=0.2"], "--set: the plateaus need 0 <= force.y_on < force.x_on < force.y_off < force.x_off <= "
                         "force.period; got 0.5, 0.2, 6.5, 9.5, 10 s"),
    (["force.measure=3"], "--set: force.measure = 3 s must fit in each plateau after its ramp: at most 2.8 s"),
    (["params.S_n1=5e-4"], "--set: params: S_n1 = 0.0005 m^2 must be smaller than S_p1 = 0.000491 m^2 (rod side)"),
    (["force"], "--set 'force': expected key=value"),
], ids=lambda x: x[0] if isinstance(x, list) else None)
def test_scenario_setting_is_refused_naming_it(sets, message):
    with pytest.raises(ScenarioError) as exc:
        scenario.load("disturbance", sets)
    msg = str(exc.value)
    assert msg.replace(str(scenario.SCENARIO_DIR) + "/", "").startswith(message), msg


def test_tracking_only_key_is_refused_on_a_constant_reference_but_not_on_tracking():
    assert scenario.load("tracking", ["reference.amp=0.01"]).reference.amp == 0.01
    with pytest.raises(ScenarioError, match=r"unknown key 'amp' in \[reference\] \(type = 'constant'\)"):
        scenario.load("disturbance", ["reference.amp=0.01"])


def test_scenario_is_typed_and_frozen():
    sc = scenario.load("disturbance", ["duration=10"])
    assert sc.scenario.duration == 10.0 and isinstance(sc.duration, float) and sc.n_periods == 10000
    assert (sc.reference.type, sc.force.type, sc.force.F_x, sc.schedule.K_cl[2]) == ("constant", "plateaus", -50.0,
                                                                                        3000.0)
    with pytest.raises(AttributeError):
        sc.force.F_x = 0.0
    assert not hasattr(sc, "data")


@pytest.mark.parametrize("argv, message", [
    (["--set", "force.F_x=-2000"], "error: --set: force.F_x = -2000 N is outside [-500, 500] N\n"),
    (["--set", "durtion=3"], "error: --set: unknown key 'durtion' in [scenario]; known: description, dt_control, "
                             "dt_plant, duration, name, section, seed, settle\n"),
    (["--set", "duration"], "error: --set 'duration': expected key=value\n"),
])
def test_run_and_sweep_clis_refuse_bad_settings_with_one_line(tmp_path, capsys, argv, message):
    assert run_cli.main(["--generated", "--scenario", "disturbance", "--quiet", "--out", str(tmp_path)] + argv) == 2
    assert capsys.readouterr().err == message
    assert sweep_cli.main(["gain_grid", "--out", str(tmp_path / "s")] + argv) == 2
    assert capsys.readouterr().err == message


# ----------------------------------------------------------------------------- eq. (64)

Q_DIST = np.array([0.35, -0.005])   # x_cd, y_cd of the disturbance scenario (section 7.2)


def _m1_and_K(lib, q, K_cart):
    """m1 = M r2^2 / (d6^2 cos th5) (eqs. 60-64, cos th5 from eq. 7) and K_cl = diag(J^T K J) (eq. 67)."""
    _, r2, _, _, _, _, c5 = paper_geometry(q)
    J = lib.jacobian(q=q)
    return P0["M"] * r2**2 / (P0["d6"] ** 2 * c5), np.diag(J.T @ np.diag(K_cart) @ J)


@pytest.mark.parametrize("K_cart, B_cl, named, which", [
    ([2000, 2000], [10, 400], "B_cl1", 2),        # B_cl1 >= 2 sqrt(m1 (K_cl1 - m1))
    ([2000, 2000], [300, 10], "B_cl2", 3),        # B_cl2 >= 2 sqrt(M (K_cl2 - M))
    ([1, 1], [300, 400], "K_cl1", 0),             # K_cl1 > m1
])
def test_infeasible_request_names_the_bound(lib, K_cart, B_cl, named, which):
    q = lib.ikm(pos=Q_DIST)
    with pytest.raises(InfeasibleGainsError) as exc:
        birthsim.feasibility.gains(lib, q, K_cart, B_cl)
    msg = str(exc.value)
    assert named in msg and "eq. (64)" in msg, msg
    m1, K = _m1_and_K(lib, q, np.asarray(K_cart, float))
    bound = {0: lambda: m1, 2: lambda: 2 * np.sqrt(m1 * (K[0] - m1)),
             3: lambda: 2 * np.sqrt(P0["M"] * (K[1] - P0["M"]))}[which]()
    printed = float(re.search(r"bound ([-+0-9.eE]+)", msg).group(1))
    assert abs(printed - bound) <= 1e-5 * bound, f"printed bound {printed}, eq. (64) gives {bound}"


def test_second_condition_of_eq64(lib):
    """K_cl2 > M alone violated.  J's second column is (sin th1, -cos th1) (eq. 3) with th1
    near 90 degrees at q = 0, so K_cl2 = K_clx sin^2 th1 + K_cly cos^2 th1 is about K_clx
    while K_cl1 is about J11^2 K_cly: K_clx = 0.5, K_cly = 500 N/m violate K_cl2 > M only."""
    q, K_cart = np.array([0.0, 0.0]), [0.5, 500.0]
    out = lib.gain_tuning(q=q, K_cart=K_cart, B_cl=[300, 400])
    assert out.margins[1] < 0 and out.margins[0] > 0 and out.margins[2] > 0, out.margins
    with pytest.raises(InfeasibleGainsError, match=r"K_cl2 = [0-9.]+ violates eq\. \(64\)"):
        birthsim.feasibility.gains(lib, q, K_cart, [300, 400])


@pytest.mark.parametrize("K_cart, B_cl, named", [([math.nan, 2000], [300, 400], "K_clx"),
                                                  ([2000, -5], [300, 400], "K_cly"),
                                                  ([2000, 2000], [math.inf, 400], "B_cl1"),
                                                  ([2000, 2000], [300, -1], "B_cl2")])
def test_non_finite_or_negative_request(lib, K_cart, B_cl, named):
    with pytest.raises(InfeasibleGainsError, match=named):
        birthsim.feasibility.gains(lib, lib.ikm(pos=Q_DIST), K_cart, B_cl)


def test_feasible_request_passes(lib):
    out = birthsim.feasibility.gains(lib, lib.ikm(pos=Q_DIST), [2000, 2000], [300, 400])   # section 7.1 values
    assert min(out.C1, out.C2, out.C5, out.C6) > 0


# ----------------------------------------------------------------------------- workspace

@pytest.mark.parametrize("pos, named", [((0.49, 0.025), "stroke y2"), ((0.0, 0.0), "stroke y2"),
                                        ((0.3, -0.5), "stroke y1"), ((math.nan, 0.0), "not finite")])
def test_position_outside_the_workspace(lib, pos, named):
    with pytest.raises(WorkspaceError, match=named):
        birthsim.workspace.check_cartesian(lib, pos)


def test_position_inside_the_workspace(lib):
    q = birthsim.workspace.check_cartesian(lib, (0.281, -0.010))       # initial pose of section 7.1
    assert np.all(np.abs(q) < [0.1, 0.2])


@pytest.mark.parametrize("q, named", [((0.12, 0.0), "stroke y1"), ((0.0, -0.21), "stroke y2")])
def test_joint_position_outside_the_workspace(lib, q, named):
    with pytest.raises(WorkspaceError, match=named):
        birthsim.workspace.check_joint(lib, q)


# ----------------------------------------------------------------------------- stale code

def _generated_copy(tmp_path):
    """A copy of generated/ (the manifest and the files whose hashes it records)."""
    dst = tmp_path / "generated"
    shutil.copytree(MANIFEST.parent, dst)
    return dst


def _mutated_manifest(tmp_path, mutate):
    m = json.loads(MANIFEST.read_text())
    mutate(m)
    path = _generated_copy(tmp_path) / "manifest.json"
    path.write_text(json.dumps(m))
    return path


def _flip_hash(m):
    h = m["content_hash"]
    m["content_hash"] = ("0" if h[0] != "0" else "1") + h[1:]


@pytest.mark.parametrize("generated", [True, False])
@pytest.mark.parametrize("mutate", [
    _flip_hash,                                                         # sources changed since generation
    lambda m: m["params"].pop(),                                        # parameter table changed
    lambda m: m["params"].reverse(),
], ids=["content_hash", "params_removed", "params_reordered"])
def test_stale_library_is_refused(tmp_path, mutate, generated):
    path = _mutated_manifest(tmp_path, mutate)
    with pytest.raises(StaleLibraryError, match="make codegen"):
        birthsim.loader.load(generated=generated, manifest_path=path)


def test_missing_library_is_refused_even_unchecked(tmp_path):
    path = _mutated_manifest(tmp_path, _flip_hash)
    with pytest.raises(StaleLibraryError, match="make codegen"):
        birthsim.loader.load(manifest_path=path, check=False)


def test_missing_manifest_is_refused(tmp_path):
    with pytest.raises(StaleLibraryError, match="make codegen"):
        birthsim.loader.load(manifest_path=tmp_path / "manifest.json")


def test_unmodified_copy_of_generated_loads(tmp_path):
    folder = _generated_copy(tmp_path)
    assert birthsim.loader.load(manifest_path=folder / "manifest.json").functions


@pytest.mark.parametrize("name", ["birthsim_gen.c", "birthsim_sizes.h", "birthsim_sim.c"])
@pytest.mark.parametrize("generated", [True, False], ids=["compiled", "casadi"])
def test_edited_generated_file_is_refused(tmp_path, name, generated):
    """An edit of any generated file is refused like a stale library, naming the file."""
    folder = _generated_copy(tmp_path)
    with open(folder / name, "a") as f:
        f.write("/* edited by hand */\n")
    with pytest.raises(StaleLibraryError, match=f"{name} was edited.*make codegen"):
        birthsim.loader.load(generated=generated, manifest_path=folder / "manifest.json")


def test_missing_generated_file_is_refused(tmp_path):
    folder = _generated_copy(tmp_path)
    (folder / "birthsim_controllers.h").unlink()
    with pytest.raises(StaleLibraryError, match="birthsim_controllers.h is missing.*make codegen"):
        birthsim.loader.load(manifest_path=folder / "manifest.json")


def test_without_sources_the_manifest_hashes_are_the_reference(tmp_path, monkeypatch):
    """Where the model sources are absent (an installed package), the check still refuses edits."""
    from birthsim_codegen import provenance
    monkeypatch.setattr(provenance, "sources_present", lambda: False)
    folder = _generated_copy(tmp_path)
    assert birthsim.loader.load(manifest_path=folder / "manifest.json").functions
    (folder / "birthsim_gen.h").write_text("/* replaced */\n")
    with pytest.raises(StaleLibraryError, match="birthsim_gen.h was edited"):
        birthsim.loader.load(manifest_path=folder / "manifest.json")


# ----------------------------------------------------------------------------- calls

@pytest.fixture(params=["lib", "sym"])
def backend(request):
    return request.getfixturevalue(request.param)


@pytest.mark.parametrize("call, error, pattern", [
    (lambda L: L.fkm(qq=[0.0, 0.0]), TypeError, "unknown input"),
    (lambda L: L.fkm(), TypeError, "missing input 'q'"),
    (lambda L: L.fkm([0.0, 0.0]), TypeError, "positional"),
    (lambda L: L.k_pneu(q=[0.0, 0.0]), TypeError, "missing input 'P'"),
    (lambda L: L.fkm(q=[0.0, 0.0, 0.0]), ValueError, "'q' has 3 entries"),
    (lambda L: L.fkm(q=0.0), ValueError, "'q' has 1 entries"),
    (lambda L: L.fkm(q=[[0.0, 0.0]]), ValueError, "'q' has shape"),             # a row, not a column
    (lambda L: L.joint_reference(pos_jet=np.zeros((4, 2))), ValueError, "'pos_jet' has shape"),
    (lambda L: L.fkm(q=[0.0, 0.0], p=np.zeros(3)), ValueError, "'p' has 3 entries"),
    (lambda L: L.fkm(q=["a", "b"]), ValueError, "could not convert"),
], ids=["unknown", "missing", "positional", "missing_second", "too_long", "scalar", "row", "matrix_transposed",
        "short_p", "text"])
def test_malformed_call(backend, call, error, pattern):
    with pytest.raises(error, match=pattern):
        call(backend)


# ----------------------------------------------------------------------------- valve maps

def _map_lines():
    return valve_map.DEFAULT_MAP.read_text().splitlines()


def _data_row(lines, k=10):
    """Index of the k-th pressure row (after the magic line, comments and the header)."""
    body = [i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")]
    return body[1 + k]


def _swap_two_flows(lines):
    i = _data_row(lines)
    cells = lines[i].split(",")
    cells[50], cells[51] = cells[51], cells[50]
    lines[i] = ",".join(cells)
    return lines, "not strictly increasing"


def _drop_a_flow(lines):
    i = _data_row(lines)
    lines[i] = lines[i].rsplit(",", 1)[0]
    return lines, rf":{i + 1}: \d+ flow values, expected \d+"


def _constant_run(lines):
    i = _data_row(lines)
    cells = lines[i].split(",")
    cells[80] = cells[79]
    lines[i] = ",".join(cells)
    return lines, "not strictly increasing"


@pytest.mark.parametrize("corrupt", [
    lambda L: (["# birthsim valve map v2"] + L[1:], "first line"),
    lambda L: (L[1:], "first line"),
    _swap_two_flows,
    _constant_run,
    _drop_a_flow,
    lambda L: (L[:_data_row(L)] + [L[_data_row(L)] + ",1e-3"] + L[_data_row(L) + 1:], "flow values"),
    lambda L: (L[:_data_row(L)] + [L[_data_row(L)].replace(",", ",abc,", 1).rsplit(",", 1)[0]]
               + L[_data_row(L) + 1:], r":\d+: could not convert string to float: 'abc'"),
    lambda L: (L[:_data_row(L)] + [L[_data_row(L) + 1], L[_data_row(L)]] + L[_data_row(L) + 2:],
               "pressure grid must be strictly increasing"),
], ids=["wrong_magic", "no_magic", "non_monotone_row", "flat_row", "ragged_short", "ragged_long", "text_cell",
        "pressures_out_of_order"])
def test_malformed_valve_map_is_refused(tmp_path, corrupt):
    lines, pattern = corrupt(_map_lines())
    f = tmp_path / "map.csv"
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(valve_map.ValveMapError, match=pattern):
        valve_map.read(f)


def test_default_valve_map_reads(tmp_path):
    U, P, Q = valve_map.read(valve_map.DEFAULT_MAP)
    assert Q.shape == (P.size, U.size) and U[0] == 0.0 and U[-1] == 10.0


# ----------------------------------------------------------------------------- issue 13: no traceback for any CLI

def _one_line(capsys, code, *fragments):
    """The CLI returned 2 and wrote one line to stderr, naming every fragment (the value and its bound)."""
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    return lines[0]


@pytest.fixture
def a_file(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("not a folder\n")
    return f


@pytest.fixture
def old_log(tmp_path):
    """A log an earlier run left (its crash log, say): never to be overwritten."""
    from birthsim.rt import ticklog
    with ticklog.Writer(tmp_path / "old", [("t", "s")], fsync_interval=0) as w:
        for i in range(1247):
            w.row([float(i)])
    return tmp_path / "old"


LOOP_BAD = [
    (["--duration", "nan"], ["--duration nan s", "[0, 604800] s"]),
    (["--duration", "-1"], ["--duration -1.0 s", "[0, 604800] s"]),
    (["--duration", "inf"], ["--duration inf s", "[0, 604800] s"]),
    (["--command-port", "99999"], ["--command-port 99999", "[0, 65535]"]),
    (["--rig", "127.0.0.1:99999"], ["127.0.0.1:99999", "[1, 65535]"]),
    (["--rig", "127.0.0.1:47000", "--local-port", "70000"], ["--local-port 70000", "[0, 65535]"]),
    (["--backend", "sim", "--virtual-clock", "--forces", "const:0,-2000"], ["F_y = -2000 N", "[-500, 500] N"]),
    (["--backend", "sim", "--virtual-clock", "--forces", "plateaus:F=50,n=100000"], ["steps", "at most 4000"]),
    (["--set", "sensor_timeout=1e9"], ["sensor_timeout = 1e+09 s", "(0, 0.1] s"]),
    (["--set", "packet_age_max=1e9"], ["packet_age_max = 1e+09 s", "(0, 0.05] s"]),
    (["--set", "tracker_timeout=1e9"], ["tracker_timeout = 1e+09 s", "(0, 0.1] s"]),
    (["--set", "p_max=2e6"], ["p_max = 2e+06 Pa", "[150000, 800000] Pa"]),
]


@pytest.mark.parametrize("argv, fragments", LOOP_BAD, ids=[" ".join(a) for a, _ in LOOP_BAD])
def test_loop_cli_refuses_bad_input_in_one_line(capsys, tmp_path, argv, fragments):
    from birthsim.rt import control_loop
    code = control_loop.main(["--command-port", "-1", "--session-file", str(tmp_path / "s.session"), *argv])
    _one_line(capsys, code, *fragments)
    assert not (tmp_path / "s.session").exists()          # no session left open by a refused start


def test_loop_and_rig_never_overwrite_a_log_and_refuse_one_under_a_file(capsys, tmp_path, old_log, a_file):
    from birthsim.rt import control_loop, rig_server, ticklog
    size = (tmp_path / "old.bin").stat().st_size
    base = ["--backend", "sim", "--virtual-clock", "--duration", "0.01", "--command-port", "-1"]
    _one_line(capsys, control_loop.main(base + ["--log", str(old_log)]), str(old_log), "never overwritten")
    _one_line(capsys, rig_server.main(["--port", "0", "--log", str(old_log)]), "never overwritten")
    assert (tmp_path / "old.bin").stat().st_size == size and len(ticklog.read(old_log)["t"]) == 1247
    _one_line(capsys, control_loop.main(base + ["--log", str(a_file / "log")]), f"{a_file} is a file, not a folder")
    _one_line(capsys, rig_server.main(["--port", "0", "--log", str(a_file / "log")]), f"{a_file} is a file")
    assert control_loop.main(base + ["--log", str(tmp_path / "new")]) == 0        # a new name is fine


RIG_BAD = [
    (["--port", "99999"], ["--port 99999", "[0, 65535]"]),
    (["--duration", "-1"], ["--duration -1.0 s", "[0, 604800] s"]),
    (["--duration", "nan"], ["--duration nan s"]),
    (["--forces", "const:2000,0"], ["F_x = 2000 N", "[-500, 500] N"]),
    (["--forces", "steps:1=0,0;ramp=1e6"], ["ramp = 1e+06 s", "(0, 60] s"]),
    (["--rt-priority", "200"], ["--rt-priority 200", "[0, 99]"]),
    (["--inject", "silence@nan+1"], ["T0 = nan s"]),
    (["--inject", "delay@1+1:50"], ["ARG = 50.0", "[0, 1]"]),
    (["--set", "command_timeout=1e9"], ["command_timeout = 1e+09 s", "(0, 0.1] s"]),
    (["--seed", "-1"], ["seed = -1", "[0, 9223372036854775807]"]),
]


@pytest.mark.parametrize("argv, fragments", RIG_BAD, ids=[" ".join(a) for a, _ in RIG_BAD])
def test_rig_cli_refuses_bad_input_in_one_line(capsys, argv, fragments):
    from birthsim.rt import rig_server
    _one_line(capsys, rig_server.main(argv), *fragments)


def test_command_client_refuses_a_bad_port_and_a_missing_control_file(capsys, tmp_path):
    from birthsim.rt import command
    _one_line(capsys, command.main(["99999", "status"]), "port 99999", "[1, 65535]")
    _one_line(capsys, command.main(["47999", "status", "--port-file", str(tmp_path / "none.json")]), "does not exist")


def test_out_under_a_regular_file_is_refused_in_one_line(capsys, a_file):
    from birthsim import verify
    out = str(a_file / "sub")
    _one_line(capsys, run_cli.main(["--generated", "--scenario", "disturbance", "--quiet", "--out", out]),
              f"--out {out}", f"{a_file} is a file, not a folder")
    _one_line(capsys, sweep_cli.main(["gain_grid", "--out", out, "--engine", "serial"]), f"--out {out}")
    _one_line(capsys, verify.main(["--out", out, "--only", "eq52"]), f"--out {out}")


@pytest.mark.parametrize("key, value, fragment", [
    ("schedule.K_cl", '["a"]', "schedule.K_cl[0] = 'a' is not a number"),
    ("force.n_periods", "-1", "force.n_periods = -1 is outside [0, 1000]"),
    ("seed", "-1", "scenario.seed = -1 is outside [0, 9223372036854775807]"),
])
def test_scenario_settings_of_the_issue_are_refused_by_every_cli(capsys, tmp_path, key, value, fragment):
    from birthsim import statics
    s = ["--set", f"{key}={value}"]
    _one_line(capsys, run_cli.main(["--generated", "--scenario", "disturbance", "--quiet", "--out", str(tmp_path)] + s),
              fragment)
    _one_line(capsys, sweep_cli.main(["gain_grid", "--out", str(tmp_path / "s"), "--engine", "serial"] + s), fragment)
    _one_line(capsys, statics.main(s), fragment)


@pytest.mark.parametrize("argv, fragment", [(["--jobs", "99999999999"], "--jobs 99999999999 is outside [1, 256]"),
                                            (["--limit", "-3"], "--limit -3")])
def test_sweep_counts_out_of_bounds(capsys, tmp_path, argv, fragment):
    _one_line(capsys, sweep_cli.main(["gain_grid", "--out", str(tmp_path)] + argv), fragment)


def test_rtlog_refuses_a_foreign_header_in_one_line(capsys, tmp_path):
    from birthsim import rtlog  # noqa: F401  (the entry point module)
    from birthsim.rt import ticklog
    for text in ("[]", '{"format": "birthsim-rtlog", "version": 1, "dtype": "<f8", "columns": 3}', "{trunc"):
        (tmp_path / "x.json").write_text(text)
        (tmp_path / "x.bin").write_bytes(b"\0" * 16)
        _one_line(capsys, ticklog.main([str(tmp_path / "x")]), str(tmp_path / "x"))


@pytest.mark.parametrize("corrupt, fragment", [
    (lambda L: L[:6] + ["P_Pa\\U_V"] + ["100000", "200000"], "at least two finite voltages"),
    (lambda L: L[:_data_row(L, 0)] + ["-50000" + L[_data_row(L, 0)][L[_data_row(L, 0)].index(","):]]
     + L[_data_row(L, 0) + 1:], "pressure -50000 Pa is below the bound 10000 Pa"),
    (lambda L: L[:_data_row(L, 0)], "needs a header line and at least two pressure rows"),
    (lambda L: L[:_data_row(L, 0) + 2], "at least 2 needed"),
], ids=["no_voltages", "negative_pressure", "no_rows", "no_row_fills_and_exhausts"])
def test_a_bad_valve_map_is_refused_in_one_line(capsys, tmp_path, corrupt, fragment):
    f = tmp_path / "map.csv"
    f.write_text("\n".join(corrupt(_map_lines())) + "\n")
    _one_line(capsys, run_cli.main(["--generated", "--scenario", "disturbance", "--plant-valve-map", str(f), "--quiet",
                                    "--no-figures", "--out", str(tmp_path / "out")]), fragment)


@pytest.mark.parametrize("text, fragment", [
    (lambda t: t[:500], "not a readable manifest"), (lambda t: "[]", "not a manifest"),
    (lambda t: "", "not a readable manifest"), (lambda t: '{"content_hash": 3}', "'content_hash' missing or not a str"),
], ids=["truncated", "list", "empty", "wrong_type"])
@pytest.mark.parametrize("generated", [True, False], ids=["compiled", "casadi"])
def test_a_truncated_or_empty_manifest_is_refused(tmp_path, text, fragment, generated):
    folder = _generated_copy(tmp_path)
    (folder / "manifest.json").write_text(text((folder / "manifest.json").read_text()))
    with pytest.raises(StaleLibraryError, match=fragment):
        birthsim.loader.load(generated=generated, manifest_path=folder / "manifest.json")


def _library_copy(tmp_path, mutate=None):
    from birthsim_codegen import provenance
    m = json.loads(MANIFEST.read_text())
    src = provenance.library_path(m["content_hash"])
    dst = tmp_path / src.name
    shutil.copy(src, dst)
    shutil.copy(provenance.library_record_path(src), provenance.library_record_path(dst))
    if mutate:
        mutate(dst)
    return dst


@pytest.mark.parametrize("mutate, fragment", [
    (lambda p: p.write_bytes(p.read_bytes()[:20000]), "SHA-256 is not the build record's"),    # bus error before
    (lambda p: p.write_bytes(np.random.default_rng(1).bytes(p.stat().st_size)), "SHA-256 is not the build record's"),
    (lambda p: p.with_name(p.name + ".json").unlink(), "has no build record"),
    (lambda p: p.with_name(p.name + ".json").write_text("[]"), "is not a build record"),
], ids=["truncated", "garbage", "no_record", "bad_record"])
def test_a_library_file_is_hash_checked_before_it_is_loaded(tmp_path, mutate, fragment):
    lib = _library_copy(tmp_path, mutate)
    with pytest.raises(StaleLibraryError, match=fragment):
        birthsim.loader.load(library=lib)
    (tmp_path / "ok").mkdir()
    assert birthsim.loader.load(library=_library_copy(tmp_path / "ok")).functions       # the unmodified copy loads


def test_clis_refuse_a_garbage_library_or_manifest_in_one_line(capsys, tmp_path, monkeypatch):
    """The loop with a missing or garbage library, the run with a truncated manifest: one line, exit 2."""
    from birthsim.rt import control_loop, rig_server
    garbage = _library_copy(tmp_path, lambda p: p.write_bytes(p.read_bytes()[:20000]))
    monkeypatch.setattr(birthsim.loader.provenance, "library_path", lambda h, build_dir=None: garbage)
    loop_argv = ["--backend", "sim", "--virtual-clock", "--duration", "0.01", "--command-port", "-1"]
    _one_line(capsys, control_loop.main(loop_argv), str(garbage), "make codegen")
    _one_line(capsys, rig_server.main(["--port", "0"]), str(garbage), "make codegen")
    monkeypatch.setattr(birthsim.loader.provenance, "library_path", lambda h, build_dir=None: tmp_path / "none.so")
    _one_line(capsys, control_loop.main(loop_argv), "not found", "make codegen")
    folder = _generated_copy(tmp_path)
    (folder / "manifest.json").write_text((folder / "manifest.json").read_text()[:300])
    d = birthsim.loader.load.__defaults__
    monkeypatch.setattr(birthsim.loader.load, "__defaults__", (d[0], folder / "manifest.json") + d[2:])
    _one_line(capsys, run_cli.main(["--generated", "--quiet", "--out", str(tmp_path / "o")]), "not a readable manifest")
    _one_line(capsys, control_loop.main(loop_argv), "not a readable manifest")


# ----------------------------------------------------------------------------- issue 22: bounded inputs

# Every file a command line reads goes through birthsim.inputs (or its twin in the valve-map reader): a
# regular file, its size capped, text that is text.  Each case runs the real command line in a process
# of its own, with a timeout: /dev/zero or a FIFO would hang it without the checks.
CLI_TIMEOUT = 300       # s: a refusal takes about 3 s (the imports); the bound only ends a hung process


def _cli(module, *argv, cwd=None, env=None):
    import os
    import subprocess
    import sys
    full_env = {**os.environ, **(env or {})}
    return subprocess.run([sys.executable, "-m", module, *map(str, argv)], capture_output=True, text=True,
                          timeout=CLI_TIMEOUT, cwd=cwd, env=full_env, stdin=subprocess.DEVNULL)


def _refused_in_one_line(proc, *fragments):
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    for f in fragments:
        assert str(f) in lines[0], (f, lines[0])
    return lines[0]


def _scenario_with_reference(folder, ref_path):
    """The disturbance scenario with its reference read from the file ``ref_path``."""
    text = scenario.SCENARIO_DIR.joinpath("disturbance.toml").read_text()
    head, _, rest = text.partition("[reference]")
    _, _, tail = rest.partition("[kpneu]")
    f = folder / "mine.toml"
    f.write_text(head + f'[reference]\ntype = "file"\npath = "{ref_path}"\n\n[kpneu]' + tail)
    return f


def _fifo(path):
    import os
    os.mkfifo(path)
    return path


def _sparse(path, size):
    """A file of ``size`` bytes that takes no disk space (a hole): enough to be refused by its size."""
    with open(path, "wb") as f:
        f.truncate(size)
    return path


BINARY = bytes(range(256)) * 8          # NUL bytes and invalid UTF-8


def _run(tmp_path, *argv):
    return _cli("birthsim.run", "--generated", "--quiet", "--no-figures", "--out", tmp_path / "out", *argv)


def test_a_trajectory_of_dev_zero_is_refused_in_one_line(tmp_path):
    _refused_in_one_line(_run(tmp_path, "--scenario", _scenario_with_reference(tmp_path, "/dev/zero")),
                         "/dev/zero", "must be a regular file", "character device")


def test_a_trajectory_fifo_binary_or_too_large_is_refused_in_one_line(tmp_path):
    from birthsim import inputs
    sc = _scenario_with_reference(tmp_path, "ref.csv")
    _fifo(tmp_path / "ref.csv")
    _refused_in_one_line(_run(tmp_path, "--scenario", sc), tmp_path / "ref.csv", "regular file", "FIFO")
    (tmp_path / "ref.csv").unlink()
    (tmp_path / "ref.csv").write_bytes(b"t,x_c,y_c\n" + BINARY)
    _refused_in_one_line(_run(tmp_path, "--scenario", sc), tmp_path / "ref.csv", "must be text")
    (tmp_path / "ref.csv").unlink()
    _sparse(tmp_path / "ref.csv", inputs.TRAJECTORY_MAX.bytes + 1)
    _refused_in_one_line(_run(tmp_path, "--scenario", sc), tmp_path / "ref.csv",
                         f"cap of 256 MiB ({inputs.TRAJECTORY_MAX.bytes} bytes)", "TRAJECTORY_MAX")


def test_a_scenario_fifo_binary_or_too_large_is_refused_in_one_line(tmp_path):
    from birthsim import inputs
    f = _fifo(tmp_path / "fifo.toml")
    _refused_in_one_line(_run(tmp_path, "--scenario", f), f, "must be a regular file", "FIFO")
    (tmp_path / "bin.toml").write_bytes(b"[scenario]\nname = \"\xff\xfe\"\n")
    _refused_in_one_line(_run(tmp_path, "--scenario", tmp_path / "bin.toml"), tmp_path / "bin.toml",
                         "must be UTF-8 text", "byte 0xff at offset 19")
    (tmp_path / "nul.toml").write_bytes(BINARY)
    _refused_in_one_line(_run(tmp_path, "--scenario", tmp_path / "nul.toml"), tmp_path / "nul.toml",
                         "must be text", "binary", "NUL byte at offset 0")
    big = _sparse(tmp_path / "big.toml", inputs.SCENARIO_MAX.bytes + 1)
    _refused_in_one_line(_run(tmp_path, "--scenario", big), big, f"{inputs.SCENARIO_MAX.bytes + 1} bytes",
                         "cap of 1 MiB", "SCENARIO_MAX")


def test_a_valve_map_device_binary_or_too_large_is_refused_in_one_line(tmp_path):
    from birthsim import inputs
    (tmp_path / "bin.csv").write_bytes(BINARY)
    for argv, fragments in [
        (["--plant-valve-map", "/dev/zero"], ["/dev/zero", "valve map must be a regular file", "character device"]),
        (["--ctl-valve-map", _fifo(tmp_path / "fifo.csv")], ["fifo.csv", "regular file", "FIFO"]),
        (["--plant-valve-map", tmp_path / "bin.csv"], ["bin.csv", "valve map must be text"]),
        (["--plant-valve-map", _sparse(tmp_path / "big.csv", inputs.VALVE_MAP_MAX.bytes + 1)],
         ["big.csv", "cap of 4 MiB", "VALVE_MAP_MAX"]),
    ]:
        _refused_in_one_line(_run(tmp_path, "--scenario", "disturbance", *argv), *fragments)
    with pytest.raises(valve_map.ValveMapError, match="cap of 4 MiB .* valve map"):     # the format's own reader
        valve_map.read(tmp_path / "big.csv")
    with pytest.raises(valve_map.ValveMapError, match="must be a regular file; this is a character device"):
        valve_map.read("/dev/zero")


HUGE_SWEEP = """
[sweep]
name = "huge"
scenario = "disturbance"
set = ["duration=10", "force.n_periods=1"]
controllers = ["backstepping"]

[grid.K_cl]
set = ["schedule.K_cl"]
linspace = [1000.0, 3000.0, {n}]

[grid.B_cl1]
set = ["schedule.B_cl1"]
linspace = [250.0, 1000.0, {n}]

[grid.B_cl2]
set = ["schedule.B_cl2"]
linspace = [500.0, 2000.0, {n}]
"""


def test_a_sweep_fifo_binary_or_too_large_is_refused_in_one_line(tmp_path):
    from birthsim import inputs
    out = tmp_path / "out"
    f = _fifo(tmp_path / "fifo.toml")
    _refused_in_one_line(_cli("birthsim.sweep", f, "--out", out, "--list"), f, "sweep file", "FIFO")
    (tmp_path / "bin.toml").write_bytes(BINARY)
    _refused_in_one_line(_cli("birthsim.sweep", tmp_path / "bin.toml", "--out", out), "bin.toml",
                         "sweep file must be text")
    big = _sparse(tmp_path / "big.toml", inputs.SWEEP_MAX.bytes + 1)
    _refused_in_one_line(_cli("birthsim.sweep", big, "--out", out), big, "cap of 4 MiB", "SWEEP_MAX")
    (tmp_path / "rec").mkdir()
    _fifo(tmp_path / "rec" / "results.jsonl")                     # the sweep's own record, in its --out
    _refused_in_one_line(_cli("birthsim.sweep", "gain_grid", "--out", tmp_path / "rec", "--list"),
                         "results.jsonl", "regular file", "FIFO")


def test_a_sweep_of_a_billion_runs_is_refused_before_expansion(tmp_path):
    from birthsim.batch import spec
    f = tmp_path / "huge.toml"
    f.write_text(HUGE_SWEEP.format(n=1000))
    for extra in ([], ["--list"]):
        _refused_in_one_line(_cli("birthsim.sweep", f, "--out", tmp_path / "out", *extra), f, "1000000000 runs",
                             "grid 1000 (K_cl) x 1000 (B_cl1) x 1000 (B_cl2) x samples 1 x controllers 1",
                             f"cap of {spec.RUNS_MAX} runs", "RUNS_MAX")
    assert not (tmp_path / "out").exists()
    f.write_text(HUGE_SWEEP.format(n=47))                          # 103,823 runs: just above the cap
    with pytest.raises(spec.SweepError, match=r"103823 runs .* cap of 100000 runs"):
        spec.load(f)


def test_list_of_a_large_sweep_streams(tmp_path):
    """64,000 runs (under the cap): the first runs are printed while the rest are still being made."""
    import subprocess
    import sys
    import threading
    f = tmp_path / "large.toml"
    f.write_text(HUGE_SWEEP.format(n=40))
    proc = subprocess.Popen([sys.executable, "-m", "birthsim.sweep", str(f), "--out", str(tmp_path / "out"),
                             "--list"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines, still_running = [], []

    def read():
        for line in proc.stdout:
            lines.append(line)
            if len(lines) == 11:                # the header and 10 runs
                still_running.append(proc.poll() is None)
                return

    try:
        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        reader.join(CLI_TIMEOUT)
        assert len(lines) == 11, (lines, proc.poll())
        assert still_running == [True]          # printed as made: 63,990 runs were still to come
        assert lines[0].split("\t")[:4] == ["run", "id", "seed", "controller"]
        assert [int(ln.split("\t")[0]) for ln in lines[1:]] == list(range(10))
    finally:
        proc.kill()
        proc.communicate(timeout=CLI_TIMEOUT)


def test_iter_tasks_gives_the_tasks_of_expand_one_at_a_time():
    import itertools
    from birthsim.batch import spec
    sp = spec.load("gain_grid")
    first = list(itertools.islice(spec.iter_tasks(sp), 4))
    assert [t["id"] for t in first] == [t["id"] for t in spec.expand(sp)[:4]]


def test_a_backend_module_that_cannot_be_imported_is_one_line(tmp_path):
    _refused_in_one_line(_cli("birthsim.loop", "--backend-module", "nosuchmod", "--command-port", "-1"),
                         "--backend-module nosuchmod", "ModuleNotFoundError", "No module named 'nosuchmod'")
    (tmp_path / "badboard.py").write_text('raise RuntimeError("no board on /dev/xyz0")\n')
    (tmp_path / "badsyntax.py").write_text("def (:\n")
    env = {"PYTHONPATH": str(tmp_path)}
    _refused_in_one_line(_cli("birthsim.loop", "--backend-module", "badboard", "--command-port", "-1", env=env),
                         "--backend-module badboard", "RuntimeError: no board on /dev/xyz0")
    _refused_in_one_line(_cli("birthsim.loop", "--backend-module", "badsyntax", "--command-port", "-1", env=env),
                         "--backend-module badsyntax", "SyntaxError")


def _log_header(base, columns=("t",)):
    base.with_name(base.name + ".json").write_text(json.dumps({"format": "birthsim-rtlog", "version": 1,
                                                               "dtype": "<f8", "columns": list(columns)}))


def test_a_tick_log_of_a_device_a_fifo_or_binary_is_refused_in_one_line(tmp_path):
    import os
    base = tmp_path / "x"
    _log_header(base)
    os.symlink("/dev/zero", tmp_path / "x.bin")                  # np.fromfile would never end
    _refused_in_one_line(_cli("birthsim.rtlog", base), "x.bin", "must be a regular file", "character device")
    _refused_in_one_line(_cli("birthsim.rt.analysis", base), "x.bin", "must be a regular file")
    (tmp_path / "x.bin").unlink()
    _fifo(tmp_path / "x.bin")
    _refused_in_one_line(_cli("birthsim.rtlog", base), "x.bin", "regular file", "FIFO")
    (tmp_path / "x.bin").unlink()
    (tmp_path / "x.bin").write_bytes(b"\0" * 16)
    _fifo(tmp_path / "x.events.jsonl")
    _refused_in_one_line(_cli("birthsim.rtlog", base), "x.events.jsonl", "regular file", "FIFO")
    (tmp_path / "x.json").write_bytes(BINARY)
    _refused_in_one_line(_cli("birthsim.rtlog", base), "x.json", "tick-log header must be text")


def test_a_summary_or_a_control_file_that_is_a_fifo_is_refused_in_one_line(tmp_path):
    _fifo(tmp_path / "summary.json")
    _refused_in_one_line(_cli("birthsim.run", "--generated", "--rerun", tmp_path / "summary.json"),
                         "summary.json", "regular file", "FIFO")
    _fifo(tmp_path / "loop.json")
    _refused_in_one_line(_cli("birthsim.rt.command", "47999", "status", "--port-file", tmp_path / "loop.json"),
                         "loop.json", "not a regular file")


def test_npz_members_are_capped_once_decompressed(tmp_path):
    """A small NPZ that decompresses past the cap (a zip bomb) is refused before NumPy reads it."""
    import io
    from birthsim import inputs
    buf = io.BytesIO()
    np.savez_compressed(buf, t=np.zeros(100_000))                 # 800 kB of zeros, a few kB compressed
    cap = inputs.Cap("TEST_MAX", 64 * 1024, "reference file")
    assert len(buf.getvalue()) < cap.bytes
    with pytest.raises(inputs.InputFileError, match=r"ref.npz: decompresses to 800\d+ bytes, above the cap of "
                                                    r"64 KiB .*TEST_MAX"):
        inputs.npz_bytes_arrays(buf.getvalue(), "ref.npz", cap)
    (tmp_path / "p.npz").write_bytes(buf.getvalue())
    assert inputs.load_npz(tmp_path / "p.npz", inputs.RUN_LOG_MAX)["t"].size == 100_000
    np.savez(tmp_path / "obj.npz", o=np.array([{"a": 1}], dtype=object))
    with pytest.raises(inputs.InputFileError, match="obj.npz: not a readable NPZ file"):   # no pickled objects
        inputs.load_npz(tmp_path / "obj.npz", inputs.RUN_LOG_MAX)


def test_sweep_progress_off_a_terminal_is_a_line_every_n_runs():
    import io
    from birthsim.batch import progress
    out = io.StringIO()
    bar = progress.Progress("sweep s", 120, enabled=True, stream=out, every=1e9)
    for _ in range(120):
        bar.update({"status": "ok"})
    lines = out.getvalue().splitlines()
    assert lines[0] == f"sweep s: 120 runs to do; a line every {progress.EVERY_RUNS} runs"
    assert [ln.split("] ")[1].split(" runs")[0] for ln in lines[1:]] == ["50/120", "100/120", "120/120"]


def test_a_parameter_file_that_is_a_device_a_fifo_binary_or_too_large_is_refused(tmp_path):
    with pytest.raises(ParameterError, match="/dev/zero: a parameter file must be a regular file"):
        params.load_toml("/dev/zero")
    with pytest.raises(ParameterError, match="fifo.toml: a parameter file must be a regular file"):
        params.load_toml(_fifo(tmp_path / "fifo.toml"))
    (tmp_path / "bin.toml").write_bytes(b"[params]\nM = \xff\n")
    with pytest.raises(ParameterError, match="bin.toml: a parameter file must be UTF-8 text"):
        params.load_toml(tmp_path / "bin.toml")
    with pytest.raises(ParameterError, match=rf"above the cap of {params.PARAM_FILE_MAX} bytes .*PARAM_FILE_MAX"):
        params.load_toml(_sparse(tmp_path / "big.toml", params.PARAM_FILE_MAX + 1))
