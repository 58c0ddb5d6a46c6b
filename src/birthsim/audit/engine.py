"""The comparison engine: a printed form against a derivation, exactly or numerically.

A :class:`Comparison` holds two SymPy expressions in the base symbols of
:mod:`.notation` (the printed form after binding, and the derivation), optionally a numerical
reference (a product function evaluated at the sample points) and its kind:

- ``"equal"``: the two expressions must be equal; the **symbolic** method proves equality
  with the exact zero test it is given, and shows inequality by a counterexample (the exact
  expressions differing at a seeded point); the **numeric** method evaluates both (or the
  printed one and the reference) at seeded random admissible points;
- ``"predicate"``: two boolean expressions must hold at the same points (numeric only).

A :class:`Check` groups the comparisons of one equation and adds what a reader needs:
the expected differences of a disagreement (verified, not asserted), variants (alternative
readings, corrected forms; they are evaluated and reported but do not set the status),
and the size of a difference along a scenario (:class:`Relevance`).

Numerical relative difference at a point: ``|p - d| / max(|d|, floor)`` with
``floor = FLOOR * rms(d)`` over the sample (or the comparison's ``scale`` for quantities
that should vanish), so that points where the quantity happens to pass through zero are
judged against its typical size.  A comparison agrees numerically if
the largest relative difference is at most :data:`RTOL_AGREE`, disagrees above
:data:`RTOL_DISAGREE`, and is inconclusive in between or if a value is not finite.
"""
from __future__ import annotations

import functools
import zlib
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import sympy as sp

RTOL_AGREE = 1e-8
RTOL_DISAGREE = 1e-5
FLOOR = 1e-3
COUNTEREXAMPLE = 1e-3     # a relative difference this large at a point is taken as proof of inequality

Sample = dict          # base symbol -> ndarray of the sample points (all of one length)


@dataclass(frozen=True)
class Comparison:
    """One printed expression against its derivation (both in base symbols)."""
    label: str
    printed: sp.Expr
    derived: sp.Expr
    kind: str = "equal"                                  # "equal" | "predicate"
    reference: Callable[[Sample], np.ndarray] | None = None   # numerical reference (e.g. the product)
    reference_name: str = ""
    scale: float = 0.0        # absolute floor of the relative difference (for quantities that should vanish)
    parts: tuple = ()         # ((printed_k, derived_k), ...) summing to (printed, derived): see Engine.proves_equal


@dataclass(frozen=True)
class Relevance:
    """The size of ``term`` along a scenario, against ``against`` (an expression, a number or None)."""
    label: str
    term: sp.Expr
    against: sp.Expr | float | None
    against_label: str | None
    unit: str


@dataclass(frozen=True)
class Difference:
    """An expected difference derived - printed of one comparison: shown in paper symbols, verified bound."""
    comparison: str         # label of the comparison it belongs to
    label: str
    paper: sp.Expr          # in paper symbols (for the reader)
    bound: sp.Expr          # in base symbols (for the verification)
    part: int | None = None  # the part of the comparison it belongs to (see Comparison.parts)


@dataclass(frozen=True)
class Variant:
    """A comparison reported beside the check (alternative reading, corrected form, cross-check)."""
    label: str
    comparison: Comparison
    method: str = "symbolic"


@dataclass
class Check:
    """Everything the verifier does for one equation of the paper."""
    id: str
    title: str
    comparisons: list[Comparison]
    method: str = "symbolic"                              # "symbolic" | "numeric"
    explain: dict[str, str] = field(default_factory=dict)  # status -> explanation
    differences: list[Difference] = field(default_factory=list)
    variants: list[Variant] = field(default_factory=list)
    relevance: list[Relevance] = field(default_factory=list)
    resample: Callable[[Sample, np.random.Generator], Sample] | None = None


@dataclass
class Outcome:
    label: str
    status: str
    method: str
    max_rel_err: float | None
    where: dict | None = None
    detail: str = ""


@dataclass
class CheckResult:
    id: str
    title: str
    status: str
    method: str
    max_rel_err: float | None
    outcomes: list[Outcome]
    explanation: str
    differences: list[tuple[str, str, str]]       # (comparison, label, derived - printed in paper symbols)
    differences_verified: list[Outcome]
    variants: list[tuple[str, Outcome]]
    relevance: list[dict]
    error: str | None = None


def _combine(statuses) -> str:
    statuses = list(statuses)
    if "disagree" in statuses:
        return "disagree"
    if "inconclusive" in statuses or not statuses:
        return "inconclusive"
    return "agree"


class Engine:
    """Runs comparisons and checks.

    ``zero_test(expr) -> bool`` is the exact test; ``draw(rng, n) -> Sample`` draws admissible
    points; ``params`` are the numerical parameter values substituted before evaluation;
    ``scenario`` (a Sample along a scenario, or None) is where relevance is measured, with
    ``scenario_time`` the symbol of its time.
    """

    def __init__(self, zero_test: Callable[[sp.Expr], bool], draw: Callable[[np.random.Generator, int], Sample],
                 params: dict, n_points: int = 400, seed: int = 20180326, scenario: Sample | None = None,
                 scenario_label: str = "scenario", scenario_time: sp.Symbol | None = None):
        self.zero_test = zero_test
        self.draw = draw
        self.params = params
        self.n_points = n_points
        self.seed = seed
        self.scenario = scenario
        self.scenario_label = scenario_label
        self.scenario_time = scenario_time

    # --- evaluation -------------------------------------------------------------------
    def rng(self, key: str) -> np.random.Generator:
        """A generator seeded by the engine seed and ``key`` (so results do not depend on the order of checks)."""
        return np.random.default_rng([self.seed, zlib.crc32(key.encode())])

    def sample(self, key: str, resample=None) -> Sample:
        rng = self.rng(key)
        s = self.draw(rng, self.n_points)
        return resample(s, rng) if resample else s

    def evaluate(self, expr, values: Sample) -> np.ndarray:
        return evaluate(expr, values, self.params)

    @staticmethod
    def _where(values: Sample, exprs, i: int) -> dict:
        syms = set()
        for e in exprs:
            syms |= sp.sympify(e).free_symbols
        return {s.name: float(f"{values[s][i]:.4g}") for s in sorted(syms, key=lambda s: s.name) if s in values}

    # --- comparisons --------------------------------------------------------------------
    def numeric(self, cmp: Comparison, key: str, resample=None, use_reference: bool = True) -> Outcome:
        """The comparison at seeded random admissible points."""
        values = self.sample(key, resample)
        p = self.evaluate(cmp.printed, values)
        use_ref = use_reference and cmp.reference is not None
        d = np.asarray(cmp.reference(values), float).reshape(-1) if use_ref else self.evaluate(cmp.derived, values)
        against = f" against {cmp.reference_name}" if use_ref else ""
        if cmp.kind == "predicate":
            mism = (p != 0) != (d != 0)
            frac = float(np.mean(mism))
            i = int(np.argmax(mism)) if mism.any() else None
            return Outcome(cmp.label, "agree" if frac == 0 else "disagree", "numeric", frac,
                           self._where(values, (cmp.printed, cmp.derived), i) if i is not None else None,
                           f"fraction of {p.size} points where the conditions differ{against}")
        finite = np.isfinite(p) & np.isfinite(d)
        if not finite.all():
            return Outcome(cmp.label, "inconclusive", "numeric", None, None,
                           f"{int((~finite).sum())} of {p.size} points not finite{against}")
        floor = max(FLOOR * float(np.sqrt(np.mean(d**2))), cmp.scale, np.finfo(float).tiny)
        rel = np.abs(p - d) / np.maximum(np.abs(d), floor)
        i = int(np.argmax(rel))
        err = float(rel[i])
        status = "agree" if err <= RTOL_AGREE else "disagree" if err > RTOL_DISAGREE else "inconclusive"
        return Outcome(cmp.label, status, "numeric", err,
                       self._where(values, (cmp.printed, cmp.derived), i) if err > RTOL_AGREE else None,
                       f"{p.size} seeded points{against}")

    def proves_equal(self, cmp: Comparison) -> bool:
        """Exact test; with ``parts``, equal parts prove equality (sufficient), else the whole is tested."""
        if cmp.parts and all(self.zero_test(p - d) for p, d in cmp.parts):
            return True
        return self.zero_test(cmp.printed - cmp.derived)

    def symbolic(self, cmp: Comparison, key: str, resample=None) -> Outcome:
        """Exact comparison of the two expressions.

        Equality is proven by the exact zero test.  Inequality is shown by a counterexample:
        the exact expressions evaluated at seeded points differ by more than RTOL_DISAGREE
        (the expected difference of a check is then verified exactly, see :meth:`run`).
        """
        if cmp.kind != "equal":
            return self.numeric(cmp, key, resample)
        num = self.numeric(cmp, key, resample, use_reference=False)
        if num.status == "disagree" and num.max_rel_err > COUNTEREXAMPLE:
            return Outcome(cmp.label, "disagree", "symbolic", num.max_rel_err, num.where,
                           "the exact difference is non-zero (counterexample at seeded points)")
        if self.proves_equal(cmp):
            return Outcome(cmp.label, "agree", "symbolic", 0.0, None, "difference simplifies to 0")
        if num.status == "disagree":
            return Outcome(cmp.label, "disagree", "symbolic", num.max_rel_err, num.where,
                           "difference does not simplify to 0")
        return Outcome(cmp.label, "inconclusive", "symbolic", num.max_rel_err, num.where,
                       "exact test left a remainder, numerically equal: an identity is missing")

    def compare(self, cmp: Comparison, method: str, key: str, resample=None) -> Outcome:
        if method == "symbolic":
            return self.symbolic(cmp, key, resample)
        return self.numeric(cmp, key, resample)

    # --- checks ------------------------------------------------------------------------
    def relevance(self, rel: Relevance) -> dict:
        if self.scenario is None:
            return {"label": rel.label, "note": "no scenario"}
        term = np.abs(self.evaluate(rel.term, self.scenario))
        i = int(np.argmax(term))
        if rel.against is None:
            ref = 0.0
        elif isinstance(rel.against, (int, float)):
            ref = float(abs(rel.against))
        else:
            ref = float(np.max(np.abs(self.evaluate(rel.against, self.scenario))))
        tvals = self.scenario.get(self.scenario_time)
        return {"label": rel.label, "scenario": self.scenario_label, "max_abs": float(term[i]),
                "at_t": None if tvals is None else float(tvals[i]), "against": rel.against_label,
                "against_max_abs": ref, "ratio": float(term[i] / ref) if ref > 0 else None, "unit": rel.unit}

    def run(self, check: Check, method: str | None = None) -> CheckResult:
        """All comparisons of a check (``method`` overrides the check's), its differences, variants, relevance."""
        method = method or check.method
        try:
            outcomes = [self.compare(c, method, f"{check.id}:{c.label}", check.resample) for c in check.comparisons]
            status = _combine(o.status for o in outcomes)
            errs = [o.max_rel_err for o in outcomes if o.max_rel_err is not None]
            verified = []
            by_cmp = {c.label: c for c in check.comparisons}
            for label in dict.fromkeys(d.comparison for d in check.differences):
                c = by_cmp[label]
                mine = [d for d in check.differences if d.comparison == label]
                extra = sum((d.bound for d in mine), sp.Integer(0))
                parts = ()
                if c.parts and all(d.part is not None for d in mine):
                    parts = tuple((p + sum((d.bound for d in mine if d.part == k), sp.Integer(0)), q)
                                  for k, (p, q) in enumerate(c.parts))
                verified.append(self.compare(Comparison(f"{label}: printed + differences", c.printed + extra,
                                                        c.derived, parts=parts),
                                             method, f"{check.id}:{label}:differences", check.resample))
            variants = [(v.label, self.compare(v.comparison, v.method, f"{check.id}:{v.label}", check.resample))
                        for v in check.variants]
            relevance = [self.relevance(r) for r in check.relevance]
            diffs = [(d.comparison, d.label, sp.sstr(d.paper)) for d in check.differences]
            return CheckResult(check.id, check.title, status, method, max(errs) if errs else None, outcomes,
                               check.explain.get(status, check.explain.get("any", "")), diffs, verified,
                               variants, relevance)
        except Exception as exc:       # the check could not run: reported, and the verifier fails
            return CheckResult(check.id, check.title, "inconclusive", method, None, [], "", [], [], [], [],
                               error=f"{type(exc).__name__}: {exc}")


def evaluate(expr, values: Sample, params: dict) -> np.ndarray:
    """expr (base symbols) at the points of ``values`` after substituting ``params``."""
    e = sp.sympify(sp.sympify(expr).xreplace(params))
    syms = sorted(e.free_symbols, key=lambda s: s.name)
    missing = [s for s in syms if s not in values]
    if missing:
        raise KeyError(f"no values for {missing}")
    n = len(next(iter(values.values())))
    f = _lambdify(tuple(syms), e)
    with np.errstate(all="ignore"):
        out = f(*[values[s] for s in syms])
    return np.broadcast_to(np.asarray(out, dtype=float), (n,)).copy()


@functools.lru_cache(maxsize=4096)
def _lambdify(syms, expr):
    return sp.lambdify(syms, expr, modules="numpy")
