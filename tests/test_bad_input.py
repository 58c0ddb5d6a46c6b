"""Acceptance 5: bad input is refused with an error that names what is wrong.

Parameters (vector, overrides, TOML files), infeasible stiffness requests (eq. 64),
positions outside the workspace, stale generated code, malformed calls of a library
function, malformed valve-map files.
"""
from __future__ import annotations

import json
import math
import re
import shutil

import numpy as np
import pytest

import birthsim
import birthsim.tuning
import birthsim.workspace
from birthsim.errors import InfeasibleGainsError, WorkspaceError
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
        birthsim.tuning.gains(lib, q, K_cart, B_cl)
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
        birthsim.tuning.gains(lib, q, K_cart, [300, 400])


@pytest.mark.parametrize("K_cart, B_cl, named", [([math.nan, 2000], [300, 400], "K_clx"),
                                                  ([2000, -5], [300, 400], "K_cly"),
                                                  ([2000, 2000], [math.inf, 400], "B_cl1"),
                                                  ([2000, 2000], [300, -1], "B_cl2")])
def test_non_finite_or_negative_request(lib, K_cart, B_cl, named):
    with pytest.raises(InfeasibleGainsError, match=named):
        birthsim.tuning.gains(lib, lib.ikm(pos=Q_DIST), K_cart, B_cl)


def test_feasible_request_passes(lib):
    out = birthsim.tuning.gains(lib, lib.ikm(pos=Q_DIST), [2000, 2000], [300, 400])   # section 7.1 values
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
               "pressure column"),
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
