"""The verifier's report: ``report.json`` (machine-readable) and ``report.md`` (a table to scan).

``report.json``::

    {"equations": [{"id": "eq52", "status": "agree" | "disagree" | "inconclusive",
                    "method": "symbolic" | "numeric", "max_rel_err": float | null, "note": str}, ...],
     "product_checks": [... same fields, ids "<function>.<output>" ...],
     "full_design": [... same fields, ids "full.<claim>" ...],
     "full_design_product_checks": [... same fields, ids "<function>.<output>" ...],
     "remarks": [str, ...], "settings": {...}, "details": {id: {...}}}

``full_design`` is the section of the full-model design (``models/backstepping_full.py``, not in
the paper), empty when it did not run; report.md then ends with the paper's sections unchanged.

Both files are deterministic for a given seed and number of points (no timings, sorted
keys, floats rounded to 6 significant digits).
"""
from __future__ import annotations

import json
from pathlib import Path

from .engine import CheckResult, Outcome

STATUSES = ("agree", "disagree", "inconclusive")
METHODS = ("symbolic", "numeric")


def _num(x):
    return None if x is None else float(f"{x:.6g}")


def _where(where: dict | None, limit: int = 8) -> str:
    if not where:
        return ""
    items = list(where.items())
    text = ", ".join(f"{k}={v:g}" for k, v in items[:limit])
    return text + (", ..." if len(items) > limit else "")


def _relevance_text(r: dict) -> str:
    if "max_abs" not in r:
        return f"{r['label']}: {r.get('note', '')}"
    if r["max_abs"] == 0:
        return f"{r['label']}: zero on the reference (a feedback term: it acts only through the errors z)"
    ratio = ("" if r["ratio"] is None or r["against"] is None
             else f" = {100 * r['ratio']:.3g} % of max {r['against']} ({r['against_max_abs']:.4g})")
    at = "" if r["at_t"] is None else f" at t = {r['at_t']:.3g} s"
    return f"{r['label']}: max {r['max_abs']:.3g} {r['unit']}{at}{ratio}"


def _outcome_text(o: Outcome) -> str:
    err = "" if o.max_rel_err is None else f", max rel. diff. {o.max_rel_err:.3g}"
    return f"{o.status} ({o.method}{err})"


def note(r: CheckResult) -> str:
    """The one-paragraph note of a check: explanation, differences, where, size, variants."""
    if r.error:
        return f"the check failed to run: {r.error}"
    parts = [r.explanation]
    if r.differences:
        verified = all(o.status == "agree" for o in r.differences_verified)
        diffs = "; ".join(f"{label}: {expr}" for _, label, expr in r.differences)
        how = "verified: printed + these = derived, " + r.differences_verified[0].method if verified else "NOT verified"
        parts.append(f"Derived - printed: {diffs} ({how}).")
    bad = [o for o in r.outcomes if o.status != "agree"]
    for o in bad:
        w = _where(o.where)
        at = f"; largest relative difference {o.max_rel_err:.3g} at {w}" if w else ""
        parts.append(f"[{o.label}] {o.status}: {o.detail}" + at + ".")
    if r.relevance:
        parts.append("Size on " + r.relevance[0].get("scenario", "the scenario") + ": "
                     + "; ".join(_relevance_text(x) for x in r.relevance) + ".")
    if r.variants:
        parts.append("Variants: " + "; ".join(f"{label}: {_outcome_text(o)}" for label, o in r.variants) + ".")
    return " ".join(p for p in parts if p)


def entry(r: CheckResult) -> dict:
    return {"id": r.id, "status": r.status, "method": r.method, "max_rel_err": _num(r.max_rel_err), "note": note(r)}


def details(r: CheckResult) -> dict:
    return {"title": r.title, "error": r.error,
            "comparisons": [{"label": o.label, "status": o.status, "method": o.method,
                             "max_rel_err": _num(o.max_rel_err), "where": o.where, "detail": o.detail}
                            for o in r.outcomes],
            "differences": [{"comparison": c, "label": label, "derived_minus_printed": expr}
                            for c, label, expr in r.differences],
            "differences_verified": [_outcome_text(o) for o in r.differences_verified],
            "variants": [{"label": label, "status": o.status, "method": o.method, "max_rel_err": _num(o.max_rel_err)}
                         for label, o in r.variants],
            "relevance": [{k: (_num(v) if isinstance(v, float) else v) for k, v in x.items()} for x in r.relevance]}


def build(results: list[CheckResult], product_results: list[CheckResult], remarks, settings: dict,
          full_results: list[CheckResult] = (), full_product_results: list[CheckResult] = ()) -> dict:
    every = list(results) + list(product_results) + list(full_results) + list(full_product_results)
    ids = [r.id for r in every]
    if len(ids) != len(set(ids)):
        raise ValueError(f"check ids are not unique: {sorted({i for i in ids if ids.count(i) > 1})}")
    return {"equations": [entry(r) for r in results],
            "product_checks": [entry(r) for r in product_results],
            "full_design": [entry(r) for r in full_results],
            "full_design_product_checks": [entry(r) for r in full_product_results],
            "remarks": list(remarks), "settings": settings,
            "details": {r.id: details(r) for r in every}}


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def _short(r: CheckResult) -> str:
    if r.error:
        return "check failed to run: " + r.error
    first = r.explanation.split(". ")[0].rstrip(".")
    return first + "."


def markdown(report: dict, results: list[CheckResult], product_results: list[CheckResult],
             full_results: list[CheckResult] = ()) -> str:
    s = report["settings"]
    counts = {st: sum(1 for e in report["equations"] if e["status"] == st) for st in STATUSES}
    lines = [
        "# Audit of the printed equations of Herzig et al. (2018)",
        "",
        f"{s['paper']}",
        "",
        f"Each printed equation is compared with what the model the paper states at that point implies (`python -m "
        f"birthsim.verify`; seed {s['seed']}, {s['n_points']} random admissible points per numerical comparison). "
        f"**{counts['agree']} agree, {counts['disagree']} disagree, {counts['inconclusive']} inconclusive.**",
        "",
        "- *symbolic*: exact SymPy comparison. Agreement is proven (the difference reduces to 0 in the field of the "
        "kinematics, see `audit/derivations.py`); a disagreement is shown by the exact expressions differing at seeded "
        "points, and its stated difference (derived - printed) is verified exactly.",
        "- *numeric*: evaluation at seeded random admissible points (|y1| <= 0.1 m, |y2| <= 0.2 m, 1-7 bar, gains "
        "satisfying (64)), against the derivation or the product's CasADi functions.",
        "- *max rel. diff.*: largest |printed - derived| / max(|derived|, 1e-3 rms(derived)) over the points "
        "(0 when proven equal).",
        "",
        "| equation | status | method | max rel. diff. | note |",
        "|---|---|---|---|---|",
    ]
    for e, r in zip(report["equations"], results, strict=True):
        err = "-" if e["max_rel_err"] is None else f"{e['max_rel_err']:.3g}"
        status = f"**{e['status']}**" if e["status"] != "agree" else e["status"]
        lines.append(f"| ({e['id'][2:]}) {_cell(r.title)} | {status} | {e['method']} | {err} | {_cell(_short(r))} |"
                     if e["id"].startswith("eq") else
                     f"| App. A {_cell(r.title)} | {status} | {e['method']} | {err} | {_cell(_short(r))} |")
    lines += ["", "## Disagreements and inconclusive checks", ""]
    for e in report["equations"]:
        if e["status"] != "agree":
            lines += [f"### {e['id']}", "", e["note"], ""]
    lines += ["## Notes on the agreeing equations", ""]
    for e in report["equations"]:
        if e["status"] == "agree":
            lines += [f"- **{e['id']}**: {e['note']}"]
    lines += ["", "## The product's functions against the audit's derivations", "",
              "The derivations of this audit (SymPy, independent of `models/`) against the product's registry "
              "functions (CasADi), numerically.", "",
              ] + _product_table(report["product_checks"])
    lines += ["", "## Remarks on the text", ""] + [f"- {x}" for x in report["remarks"]] + [""]
    if report.get("full_design"):
        lines += full_design_markdown(report, full_results)
    return "\n".join(lines)


FULL_DESIGN_TITLE = "## Full-model design (not in the paper)"


def _status_cell(status: str) -> str:
    return status if status == "agree" else f"**{status}**"


def _product_table(checks: list[dict]) -> list[str]:
    """The product cross-checks as a table (function.output, status, max rel. diff.), then notes on the others."""
    lines = ["| function.output | status | max rel. diff. |", "|---|---|---|"]
    for e in checks:
        err = "-" if e["max_rel_err"] is None else f"{e['max_rel_err']:.3g}"
        lines.append(f"| `{e['id']}` | {_status_cell(e['status'])} | {err} |")
    for e in checks:
        if e["status"] != "agree":
            lines += ["", f"- `{e['id']}`: {e['note']}"]
    return lines


def full_design_markdown(report: dict, full_results: list[CheckResult]) -> list[str]:
    """The section of the full-model design: its claims, as the paper's equations, and its product checks."""
    counts = {st: sum(1 for e in report["full_design"] if e["status"] == st) for st in STATUSES}
    lines = [
        FULL_DESIGN_TITLE, "",
        "The third controller, `backstepping_full`, is the project's own design on the full model "
        "(`models/backstepping_full.py`, `models/control_model_full.py`). Each claim its docstrings state is "
        "compared with an independent SymPy derivation from the stated models (`audit/full_derivations.py`: the "
        "point-mass mechanics (5) of the Lagrangian, friction (9), rod forces (8), the chambers (13) with dead "
        "volumes), with the same engine, methods and tolerances as the paper's equations. The design algebra is "
        "proven for a general invertible J with M(q) = M J^T J, itself proven on the kinematics of (2); K_cart and "
        "B_cart are symbolic symmetric matrices. "
        f"**{counts['agree']} agree, {counts['disagree']} disagree, {counts['inconclusive']} inconclusive.**", "",
        "What `full.lyapunov` proves is a statement about the nominal closed loop: the control model closed by the "
        "laws, applied continuously, with the Coulomb direction held. It does not cover the implemented loop (the "
        "plant against the control model, the direction re-evaluated every period, the 1 ms zero-order hold), along "
        "which V increases over 43.5 % of the control periods of tracking 7.1 and 34.6 % of the disturbance run 7.2 "
        "(`python -m birthsim.audit.lyapunov_run`); nor, with a moving reference, does LaSalle's invariance "
        "principle, the loop being time-varying.", "",
        "| claim | status | method | max rel. diff. | note |",
        "|---|---|---|---|---|",
    ]
    for e, r in zip(report["full_design"], full_results, strict=True):
        err = "-" if e["max_rel_err"] is None else f"{e['max_rel_err']:.3g}"
        lines.append(f"| `{e['id']}` {_cell(r.title)} | {_status_cell(e['status'])} | {e['method']} | {err} | "
                     f"{_cell(_short(r))} |")
    lines += ["", "### Notes on the full-model claims", ""]
    lines += [f"- **{e['id']}** ({e['status']}): {e['note']}" for e in report["full_design"]]
    if report.get("full_design_product_checks"):
        lines += ["", "### The product's full-model functions against the audit's derivation", "",
                  "The registry functions of the full design (CasADi) against the derivation above, numerically, at "
                  "seeded points of the product's schedule (K_cart diagonal).", ""]
        lines += _product_table(report["full_design_product_checks"])
    return lines + [""]


def write(out: Path, results: list[CheckResult], product_results: list[CheckResult], remarks, settings: dict,
          full_results: list[CheckResult] = (), full_product_results: list[CheckResult] = ()) -> dict:
    """Write report.json and report.md into ``out``; returns the JSON object."""
    out.mkdir(parents=True, exist_ok=True)
    report = build(results, product_results, remarks, settings, full_results, full_product_results)
    (out / "report.json").write_text(json.dumps(report, indent=2, sort_keys=True) + "\n")
    (out / "report.md").write_text(markdown(report, results, product_results, full_results))
    return report
