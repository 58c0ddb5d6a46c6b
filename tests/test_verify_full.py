"""The audit's section for the full-model design (models/backstepping_full.py): ``python -m birthsim.verify``.

What is tested:

- the stated claims agree with the audit's derivation, by the symbolic and by the numeric method,
  and the product's full-model functions agree with the derivation;
- the verifier can fail: a claim with a dropped cross term in the force loop, a diagonal-only
  spring in the closed loop (a), a flipped sign (in (b), in F* at rest), a stiffness without the
  dead volumes, a diagonal-only deflection law is reported as disagree by both methods (the
  numeric one against the product's function where the claim has a twin there), through the
  same injection point as the paper's forms (a subclass of :class:`DesignClaims`); a product
  function that is off is reported too;
- a mutation never reaches the derivation's premises;
- the report: the section in report.json and report.md, the paper's sections unchanged by it,
  and two runs (separate processes, different hash seeds) writing the same files.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import sympy as sp

from birthsim import audit, verify
from birthsim.audit import engine, full_catalogue, full_derivations, product, report
from birthsim.audit import full_claims as fc
from birthsim.audit import full_notation as f
from birthsim.audit import notation as n
from birthsim.audit.full_claims import DesignClaims

N_POINTS = 60
FULL_IDS = list(full_catalogue.FULL_ORDER)


# --------------------------------------------------------------------------- mutated claims
class DroppedCrossTerm(DesignClaims):
    """Step 3 without the cross term -(M G_F)^T de (the one that cancels z_F's coupling into (a))."""

    def force_loop(self):
        return {**super().force_loop(), "dz_F": -fc.C_F * fc.z_F - fc.K_iF * fc.xi_F}


class DiagonalSpring(DesignClaims):
    """(a) with diag(K_cart) e for K_cart e (the off-diagonal stiffness lost)."""

    def closed_loop(self):
        K_diag = sp.diag(fc.K_cart[0, 0], fc.K_cart[1, 1])
        return {"pddot": fc.pddot_d - (K_diag * fc.e + fc.B_cart * fc.de) / n.M}


class FlippedDamping(DesignClaims):
    """(b) with +de^T B_cart de."""

    def lyapunov_rate(self):
        return {"dV": super().lyapunov_rate()["dV"] + 2 * (fc.de.T * fc.B_cart * fc.de)[0, 0]}


class FlippedGravity(DesignClaims):
    """F* at rest with -G."""

    def virtual_force_at_rest(self):
        return {"F*": fc.F_pext - fc.G - fc.J.T * fc.K_cart * fc.e}


class NoDeadVolume(DesignClaims):
    """K_pneu of (15) on the lengths without dead volumes (the paper's control model)."""

    def k_pneu(self, i):
        c = n.CYL[i]
        L_p, L_n = c["l"] / 2 + c["y"], c["l"] / 2 - c["y"]
        return {"K_pneu": n.k * (c["P_p"] * c["S_p"] / L_p + c["P_n"] * c["S_n"] / L_n)}


class DiagonalDeflection(DesignClaims):
    """The deflection law with diag(K_cart) for K_cart."""

    def deflection(self):
        K_diag = sp.diag(fc.K_cart[0, 0], fc.K_cart[1, 1])
        return {"balance": fc.J.T * (fc.F_c - K_diag * fc.e), "e": K_diag.inv() * fc.F_c}


def _run(claims, ids, method=None):
    res = audit.run(claims=claims, ids=ids, n_points=N_POINTS, product=False, method=method)
    assert not res.results, "only the full design's checks were asked for"
    for r in res.full_results:
        assert r.error is None, r.error
    return {r.id: r for r in res.full_results}


@pytest.mark.parametrize("method", ["symbolic", "numeric"])
def test_the_stated_claims_agree(method):
    for cid, r in _run(DesignClaims(), FULL_IDS, method).items():
        assert r.status == "agree", report.note(r)
        assert r.method == method
        assert r.max_rel_err is not None and r.max_rel_err <= engine.RTOL_AGREE, cid


@pytest.mark.parametrize("method", ["symbolic", "numeric"])
@pytest.mark.parametrize("claims, disagreeing", [
    (DroppedCrossTerm(), {"full.lyapunov"}),
    (DiagonalSpring(), {"full.virtual_force", "full.deflection", "full.lyapunov"}),
    (FlippedDamping(), {"full.lyapunov"}),
    (FlippedGravity(), {"full.virtual_force"}),
    (NoDeadVolume(), {"full.pneumatics"}),
    (DiagonalDeflection(), {"full.deflection"}),
], ids=lambda x: x.__class__.__name__ if isinstance(x, DesignClaims) else None)
def test_mutated_claims_are_judged_both_ways(claims, disagreeing, method):
    for cid, r in _run(claims, sorted(disagreeing), method).items():
        assert r.status == "disagree", (cid, report.note(r))
        assert r.max_rel_err > engine.RTOL_DISAGREE
        assert "largest relative difference" in report.note(r), "a disagreement says where it occurs"


def test_a_mutation_stays_local():
    """The checks a mutation does not touch still agree (here: all but the Lyapunov claim)."""
    res = _run(DroppedCrossTerm(), FULL_IDS, "numeric")
    assert {cid for cid, r in res.items() if r.status != "agree"} == {"full.lyapunov"}


def test_numeric_method_compares_with_the_product():
    """Claims with a twin in the product are judged against it under the numeric method."""
    cat = full_catalogue.FullCatalogue(NoDeadVolume())
    chk = cat.pneumatics()
    twins = [c for c in chk.comparisons if c.reference is not None]
    assert {c.reference_name for c in twins} >= {"the product's k_pneu_full.K[0]", "the product's k_pneu_full.K[1]"}
    r = audit.make_engine(N_POINTS).run(chk, "numeric")
    bad = [o for o in r.outcomes if o.status == "disagree"]
    assert bad and all("against the product's k_pneu_full" in o.detail for o in bad)
    f_star = [c for c in full_catalogue.FullCatalogue().virtual_force().comparisons if c.reference is not None]
    assert [c.reference_name for c in f_star] == [f"the product's full_virtual_controls.F_star[{j}]" for j in (0, 1)]


def test_a_mutation_never_reaches_the_premises():
    """The derivation's premises (chambers, stiffness state, errors) are the canonical claims."""
    before = full_derivations.pneumatic_rates(1)
    full_catalogue.FullCatalogue(NoDeadVolume()).checks()
    assert full_derivations.pneumatic_rates(1) == before
    assert full_derivations.virtual_force(DesignClaims()) == full_derivations.virtual_force(fc.CLAIMS)


def test_product_functions_agree_and_an_error_in_one_is_found(monkeypatch):
    eng = audit.make_engine(N_POINTS)
    checks = full_catalogue.full_product_checks()
    ids = [c.id for c in checks]
    for name in ("k_pneu_full.K", "full_virtual_controls.F_star", "full_virtual_controls.dF_star", "full_laws.u",
                 "full_laws.V", "full_laws.V_dot", "full_control_model_rhs.Xdot", "cartesian_tuning.margins"):
        assert name in ids
    for c in checks:
        r = eng.run(c)
        assert r.error is None and r.status == "agree", (c.id, report.note(r))
    real = product.call

    def off(name, values):                   # the product's V_dot off by 1e-4 of the damping term's size
        out = real(name, values)
        if name == "full_laws":
            out = {**out, "V_dot": out["V_dot"] * (1 + 1e-4)}
        return out
    monkeypatch.setattr(product, "call", off)
    (v_dot,) = [c for c in checks if c.id == "full_laws.V_dot"]
    assert eng.run(v_dot).status == "disagree"


# --------------------------------------------------------------------------- the report and the CLI
@pytest.fixture(scope="module")
def full_only_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("verify_full")
    assert verify.main(["--out", str(out), "--points", str(N_POINTS), "--only", "eq28", *FULL_IDS]) == 0
    return out, json.loads((out / "report.json").read_text())


def test_report_section(full_only_report):
    out, rep = full_only_report
    assert [e["id"] for e in rep["full_design"]] == FULL_IDS
    for e in rep["full_design"] + rep["full_design_product_checks"]:
        assert set(e) == {"id", "status", "method", "max_rel_err", "note"}
        assert e["status"] == "agree", e
        assert e["method"] in ("symbolic", "numeric") and e["note"]
    assert [e["id"] for e in rep["equations"]] == ["eq28"]
    ids = [e["id"] for k in ("equations", "product_checks", "full_design", "full_design_product_checks")
           for e in rep[k]]
    assert len(ids) == len(set(ids)) and set(ids) == set(rep["details"])
    md = (out / "report.md").read_text()
    assert report.FULL_DESIGN_TITLE in md
    for cid in FULL_IDS:
        assert f"| `{cid}` " in md


def test_the_paper_sections_are_unchanged_by_the_full_section(tmp_path):
    args = ["--points", "20", "--only", "eq28", "eq52", "full.deflection", "--no-product"]
    assert verify.main(["--out", str(tmp_path / "with"), *args]) == 0
    assert verify.main(["--out", str(tmp_path / "without"), *args, "--no-full"]) == 0
    with_, without = ((tmp_path / d / "report.md").read_text() for d in ("with", "without"))
    assert report.FULL_DESIGN_TITLE not in without
    assert with_.startswith(without) and report.FULL_DESIGN_TITLE in with_[len(without):]
    jw, jo = (json.loads((tmp_path / d / "report.json").read_text()) for d in ("with", "without"))
    assert jo["full_design"] == [] and [e["id"] for e in jw["full_design"]] == ["full.deflection"]
    for key in ("equations", "product_checks", "remarks", "settings"):
        assert jw[key] == jo[key]


def test_paper_only_runs_have_no_full_section(tmp_path):
    assert verify.main(["--out", str(tmp_path), "--points", "20", "--only", "eq52", "--no-product"]) == 0
    assert json.loads((tmp_path / "report.json").read_text())["full_design"] == []


def test_unknown_full_id_is_refused(tmp_path):
    with pytest.raises(SystemExit):
        verify.main(["--out", str(tmp_path), "--only", "full.nonexistent"])


def _run_cli(out, hash_seed):
    env = {**os.environ, "PYTHONHASHSEED": str(hash_seed)}
    args = [sys.executable, "-m", "birthsim.verify", "--out", str(out), "--points", "30",
            "--only", "full.pneumatics", "full.deflection", "full.lyapunov"]
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=600)


def test_two_runs_write_the_same_files(tmp_path):
    a, b = _run_cli(tmp_path / "a", 1), _run_cli(tmp_path / "b", 2)
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    for name in ("report.json", "report.md"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    assert json.loads((tmp_path / "a" / "report.json").read_text())["full_design_product_checks"]


def test_the_error_coordinates_are_a_change_of_variables():
    """F* (the map's only non-trivial part) is free of the variables it replaces, and e, de map back."""
    coords = full_derivations.error_coordinates(fc.CLAIMS)
    err = fc.CLAIMS.errors()
    assert [sp.expand(x.xreplace(coords)) for x in err["e"]] == [f.e_x, f.e_y]
    assert [sp.expand(x.xreplace(coords)) for x in err["de"]] == [f.de_x, f.de_y]
