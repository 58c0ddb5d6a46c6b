"""The audit of the paper's printed equations: ``python -m birthsim.verify``.

What is tested:

- the verifier can fail: a printed form with a flipped sign or a dropped factor is reported
  as disagree, the correct one as agree — for the symbolic and for the numeric method (the
  numeric one against the product's functions), through the same injection point a user has
  (a subclass of :class:`PrintedForms`);
- the comparison engine on its own (an exact proof, a counterexample, a predicate);
- reproducibility: two runs (separate processes, different hash seeds) write the same JSON;
- report.json has the required schema and ids, report.md the table;
- the exit status: 0 when every check ran (whatever the paper's status), non-zero when a
  check could not run;
- the findings themselves (a regression guard): which printed equations agree.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest
import sympy as sp

from birthsim import audit, verify
from birthsim.audit import catalogue, derivations, engine, notation as n, paper_forms, report, space
from birthsim.audit.paper_forms import PrintedForms

N_POINTS = 60

REQUIRED_IDS = (["eq2", "eq3", "eq4", "eq6", "eq7", "eq9", "eq15", "eq16", "eq17", "eq18"]
                + [f"eq{i}" for i in range(24, 32)] + ["eq33"] + [f"eq{i}" for i in range(35, 39)]
                + ["eq43", "eq44", "eq46", "eq47", "eq48", "eq49", "eq51", "eq52", "eq54", "eq56",
                   "eq58", "eq59", "eq60", "eq62", "eq63", "eq64", "eq67", "appA"])

EXPECTED_DISAGREE = {"eq36", "eq43", "eq44", "eq47", "eq48", "eq49", "eq51", "eq52", "eq54", "eq56",
                     "eq57", "eq58", "appA"}


# --------------------------------------------------------------------------- mutated printed forms
class FlippedSign28(PrintedForms):
    """(28) with the sign of the z2 term flipped."""

    def eq28(self):
        return {"F*_pneu2": n.F_pext2 + n.F_f2 + n.M * (n.a_d2 + n.z1 * (n.C1**2 - 1) + n.z2 * (n.C1 + n.C2))}


class DroppedFactor31(PrintedForms):
    """(31) with the factor l2 of f3 dropped."""

    def eq31(self):
        q = super().eq31()["q_mA2"]
        f3 = -n.l2 * (n.C1 + n.C2 + n.C3) / (2 * n.k * n.r * n.T)
        return {"q_mA2": q - f3 * n.z3 + (f3 / n.l2) * n.z3}


class DroppedFactor2Of52(PrintedForms):
    """A 'fixed' (52) that still drops the factor 2 of 2 y1 q_mA1/l1 (with the right sign)."""

    def eq52(self):
        q = super().eq52()["q_mT1"].xreplace({n.dK_pneu1: n.dK_pneud1})
        return {"q_mT1": q + 2 * n.y1 * n.q_ma1 / n.l1 + n.y1 * n.q_ma1 / n.l1}


class Corrected52(PrintedForms):
    """(52) as the derivation has it: K_pneud1 dot, + 2 y1 q_mA1/l1."""

    def eq52(self):
        q = super().eq52()["q_mT1"].xreplace({n.dK_pneu1: n.dK_pneud1})
        return {"q_mT1": q + 4 * n.y1 * n.q_ma1 / n.l1}


class Corrected44(PrintedForms):
    """(44) with the full Coriolis compensation 2 M v1 v2 (y2+k2)/(d6^2 cos theta5)."""

    def eq44(self):
        F = super().eq44()["F*_pneu1"]
        return {"F*_pneu1": F + n.M * n.v1 * n.v2 * (n.y2 + n.k2) / (n.d6**2 * sp.cos(n.th5))}


def _status(forms, cid, method=None):
    res = audit.run(forms=forms, ids=[cid], n_points=N_POINTS, product=False, method=method)
    (r,) = res.results
    assert r.error is None, r.error
    return r


@pytest.mark.parametrize("method", ["symbolic", "numeric"])
@pytest.mark.parametrize("forms, cid, expected", [
    (PrintedForms(), "eq28", "agree"),
    (FlippedSign28(), "eq28", "disagree"),
    (PrintedForms(), "eq31", "agree"),
    (DroppedFactor31(), "eq31", "disagree"),
    (PrintedForms(), "eq52", "disagree"),
    (Corrected52(), "eq52", "agree"),
    (DroppedFactor2Of52(), "eq52", "disagree"),
    (PrintedForms(), "eq44", "disagree"),
    (Corrected44(), "eq44", "agree"),
], ids=lambda x: x.__class__.__name__ if isinstance(x, PrintedForms) else str(x))
def test_injected_forms_are_judged_both_ways(forms, cid, expected, method):
    r = _status(forms, cid, method)
    assert r.status == expected, report.note(r)
    assert r.method == method
    if expected == "agree":
        assert r.max_rel_err is not None and r.max_rel_err <= engine.RTOL_AGREE
    else:
        assert r.max_rel_err > engine.RTOL_DISAGREE


def test_numeric_method_compares_with_the_product():
    """Under the numeric method, a comparison with a twin in the product is judged against it."""
    chk = catalogue.Catalogue(FlippedSign28()).eq28()
    (cmp,) = chk.comparisons
    assert cmp.reference is not None and "virtual_controls" in cmp.reference_name
    r = audit.make_engine(N_POINTS).run(chk, "numeric")
    assert r.status == "disagree" and "against the product's virtual_controls" in r.outcomes[0].detail


def test_a_mutation_changes_the_derivation_side_nowhere():
    """Derivations read the canonical forms: a caller's mutation cannot leak into them."""
    before = derivations.backstepping().F2s
    catalogue.Catalogue(FlippedSign28())
    assert derivations.backstepping().F2s == before


# --------------------------------------------------------------------------- the engine alone
def _engine():
    return engine.Engine(derivations.is_zero, space.draw, n.PARAM_VALUES, n_points=N_POINTS)


def test_engine_proves_an_identity_of_the_kinematic_field():
    """r4 cos theta5 = d3 cos(theta1 - gamma3) needs the radical relation: proven exactly."""
    b = derivations.geometry_bindings()
    lhs = derivations.bind(n.r4 * sp.cos(n.th5), b)
    rhs = derivations.bind(n.d3 * sp.cos(n.th1 - n.gamma3), b)
    out = _engine().symbolic(engine.Comparison("identity", lhs, rhs), "t1")
    assert (out.status, out.method, out.max_rel_err) == ("agree", "symbolic", 0.0)


@pytest.mark.parametrize("method", ["symbolic", "numeric"])
@pytest.mark.parametrize("factor, expected", [(1, "agree"), (-1, "disagree"), (2, "disagree")])
def test_engine_sign_and_factor(method, factor, expected):
    e = derivations.backstepping().qT1
    out = _engine().compare(engine.Comparison("qT1", factor * e, e), method, "t2")
    assert out.status == expected
    if expected == "disagree":
        assert out.where, "a disagreement says where it occurs"


def test_engine_predicate():
    x = n.K_clx
    eng = _engine()
    assert eng.numeric(engine.Comparison("p", x > 2000, 2000 < x, kind="predicate"), "t3").status == "agree"
    bad = eng.numeric(engine.Comparison("p", x > 2000, x > 2500, kind="predicate"), "t3")
    assert bad.status == "disagree" and 0 < bad.max_rel_err < 1


def test_engine_is_seeded_per_check():
    eng = _engine()
    a, b = eng.sample("eq52:x"), eng.sample("eq52:x")
    assert all(np.array_equal(a[s], b[s]) for s in a)
    assert not np.array_equal(a[n.y1], eng.sample("eq53:x")[n.y1])


def test_admissible_points():
    s = space.draw(np.random.default_rng(0), 500)
    assert np.all(np.abs(s[n.y1]) <= 0.1) and np.all(np.abs(s[n.y2]) <= 0.2)
    for P in (n.P_p1, n.P_n1, n.P_p2, n.P_n2):
        assert np.all((s[P] >= 1e5) & (s[P] <= 7e5))
    for C in (n.C1, n.C2, n.C5, n.C6):
        assert np.all(s[C] > 0)


# --------------------------------------------------------------------------- the CLI and the report
@pytest.fixture(scope="module")
def full_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("verify")
    assert verify.main(["--out", str(out), "--points", str(N_POINTS)]) == 0
    return out, json.loads((out / "report.json").read_text())


def test_report_schema_and_ids(full_report):
    out, rep = full_report
    ids = [e["id"] for e in rep["equations"]]
    assert len(ids) == len(set(ids))
    assert set(REQUIRED_IDS) <= set(ids)
    for e in rep["equations"] + rep["product_checks"]:
        assert set(e) == {"id", "status", "method", "max_rel_err", "note"}
        assert e["status"] in ("agree", "disagree", "inconclusive")
        assert e["method"] in ("symbolic", "numeric")
        assert e["max_rel_err"] is None or (isinstance(e["max_rel_err"], float) and e["max_rel_err"] >= 0)
        assert isinstance(e["note"], str) and e["note"]
    assert all(re.fullmatch(r"eq\d+|appA", i) for i in ids)
    md = (out / "report.md").read_text()
    assert "| equation | status | method | max rel. diff. | note |" in md
    for i in REQUIRED_IDS:
        assert (f"| ({i[2:]}) " if i.startswith("eq") else "| App. A ") in md


def test_findings(full_report):
    """Regression guard on what the audit finds (see the report for the reasons)."""
    _, rep = full_report
    status = {e["id"]: e["status"] for e in rep["equations"]}
    assert {i for i, s in status.items() if s == "disagree"} == EXPECTED_DISAGREE
    assert not [i for i, s in status.items() if s == "inconclusive"]
    assert all(e["status"] == "agree" for e in rep["product_checks"]), rep["product_checks"]
    notes = {e["id"]: e["note"] for e in rep["equations"]}
    assert "4*q_mA1*y1/l1" in notes["eq52"]
    for i, text in notes.items():          # every stated difference is verified, none asserted
        if "Derived - printed" in text:
            assert "(verified: printed + these = derived" in text, i
    # each disagreement says where its largest difference occurs
    for e in rep["equations"]:
        if e["status"] == "disagree":
            assert "largest relative difference" in e["note"], e["id"]


def _run_cli(out, hash_seed):
    env = {**os.environ, "PYTHONHASHSEED": str(hash_seed)}
    args = [sys.executable, "-m", "birthsim.verify", "--out", str(out), "--points", "30",
            "--only", "eq4", "eq28", "eq44", "eq52", "eq64", "eq67"]
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=600)


def test_two_runs_write_the_same_json(tmp_path):
    a, b = _run_cli(tmp_path / "a", 1), _run_cli(tmp_path / "b", 2)
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    ja, jb = (tmp_path / "a" / "report.json").read_bytes(), (tmp_path / "b" / "report.json").read_bytes()
    assert ja == jb
    assert (tmp_path / "a" / "report.md").read_bytes() == (tmp_path / "b" / "report.md").read_bytes()


def test_exit_status_only_fails_when_a_check_cannot_run(tmp_path, monkeypatch):
    # the paper disagreeing is not a failure
    assert verify.main(["--out", str(tmp_path / "ok"), "--points", "20", "--only", "eq52", "--no-product"]) == 0

    def broken(self):
        raise RuntimeError("injected")
    monkeypatch.setattr(catalogue.Catalogue, "eq4", broken)
    assert verify.main(["--out", str(tmp_path / "bad"), "--points", "20", "--only", "eq4", "--no-product"]) != 0


def test_a_check_error_is_reported_not_raised(tmp_path, monkeypatch):
    chk = catalogue.Catalogue().eq24()
    chk.comparisons[0] = engine.Comparison("broken", n.y1 + sp.Symbol("not_sampled"), n.y1)
    r = audit.make_engine(20).run(chk, "numeric")
    assert r.status == "inconclusive" and "not_sampled" in r.error
    rep = report.build([r], [], [], {"paper": "", "seed": 0, "n_points": 20})
    assert rep["equations"][0]["note"].startswith("the check failed to run")


def test_printed_forms_are_apart_from_the_models():
    """models/ never imports the audit; the audit's printed forms are the only typed ones."""
    import pathlib
    models = pathlib.Path(paper_forms.__file__).resolve().parents[3] / "models"
    for f in models.glob("*.py"):
        assert "audit" not in f.read_text(), f
