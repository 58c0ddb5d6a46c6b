"""Audit of the paper's printed equations: where they agree with what the paper's
own stated models imply, and where they do not.

Modules, one job each:

- :mod:`.notation`: the paper's notation as SymPy symbols;
- :mod:`.paper_forms`: the printed equations, typed once as printed (with the readings of
  garbled text);
- :mod:`.derivations`: SymPy re-derivations from the stated models, and the exact zero test;
- :mod:`.engine`: the comparison engine (symbolic and numeric, seeded);
- :mod:`.space`, :mod:`.tracking_sample`: admissible random points; the tracking scenario of 7.1;
- :mod:`.product`: the product's CasADi functions as numerical references;
- :mod:`.catalogue`: the checks, equation by equation;
- :mod:`.report`: report.json and report.md.

The full-model design (``models/backstepping_full.py``, not in the paper) has its own section,
checked the same way: :mod:`.full_notation`, :mod:`.full_claims` (its stated forms),
:mod:`.full_derivations`, :mod:`.full_space`, :mod:`.full_catalogue`.

``birthsim.audit.run()`` runs everything; ``python -m birthsim.verify`` writes the report.
"""
from __future__ import annotations

from dataclasses import dataclass, field

DEFAULT_POINTS = 400
DEFAULT_SEED = 20180326
PAPER = ("Herzig, Moreau, Redarce, Abry, Brun, Nonlinear position and stiffness Backstepping controller for a "
         "two Degrees of Freedom pneumatic robot, Control Engineering Practice 73 (2018) 26-39.")


@dataclass
class AuditResult:
    results: list
    product_results: list
    remarks: tuple
    settings: dict
    full_results: list = field(default_factory=list)          # the full-model design's claims
    full_product_results: list = field(default_factory=list)  # its product cross-checks

    @property
    def failed(self) -> list:
        """The checks that could not run (their error is in the report)."""
        return [r for r in self.results + self.product_results + self.full_results + self.full_product_results
                if r.error]


def make_engine(n_points: int = DEFAULT_POINTS, seed: int = DEFAULT_SEED):
    """The engine with the admissible space, Table 3's parameters and the tracking scenario."""
    from . import derivations, engine, full_space, notation, space, tracking_sample
    # the paper's parameters and the full design's (dead volumes, bandwidth ratio): disjoint symbols
    return engine.Engine(derivations.is_zero, space.draw, full_space.PARAM_VALUES, n_points=n_points, seed=seed,
                         scenario=tracking_sample.tracking(), scenario_label=tracking_sample.LABEL,
                         scenario_time=notation.t)


def is_full_id(check_id: str) -> bool:
    """Ids of the full-model design's checks start with ``full.``."""
    return check_id.startswith("full.")


def run(forms=None, ids=None, n_points: int = DEFAULT_POINTS, seed: int = DEFAULT_SEED, product: bool = True,
        method: str | None = None, claims=None, full: bool | None = None, progress=None) -> AuditResult:
    """Run the checks (all, or ``ids``) for the printed forms ``forms`` (default: the paper's) and the
    full-model design's stated forms ``claims`` (default: as stated in models/).

    ``ids`` may name the paper's checks and the full design's (``full.*``).  The full design's section
    runs when ``full`` is True, or when ``full`` is None and ``ids`` is None or names one of its checks;
    its product cross-checks run with it when ``product``.  ``progress(section, done, total, check_id)``, if
    given, is called after each check (``make verify`` prints it).
    """
    from . import catalogue, full_catalogue, paper_forms
    eng = make_engine(n_points, seed)
    paper_ids = None if ids is None else [i for i in ids if not is_full_id(i)]
    full_ids = None if ids is None else [i for i in ids if is_full_id(i)]
    cat = catalogue.Catalogue(forms or paper_forms.FORMS)
    if full is None:
        full = ids is None or bool(full_ids)
    sections = [                                    # (name, checks, method), built as they are reached
        ("the paper's equations", lambda: cat.checks(paper_ids) if paper_ids is None or paper_ids else [], method),
        ("product cross-checks", lambda: catalogue.product_checks() if product else [], None),
        ("full-model design", lambda: full_catalogue.FullCatalogue(claims or full_catalogue.CLAIMS).checks(
            full_ids or None) if full else [], method),
        ("full-model product cross-checks",
         lambda: full_catalogue.full_product_checks() if full and product else [], None)]
    out = []
    for name, make, m in sections:
        checks = list(make())
        out.append([])
        for i, c in enumerate(checks, start=1):
            out[-1].append(eng.run(c, m))
            if progress is not None:
                progress(name, i, len(checks), c.id)
    results, product_results, full_results, full_product_results = out
    settings = {"paper": PAPER, "seed": seed, "n_points": n_points}
    return AuditResult(results, product_results, paper_forms.REMARKS, settings, full_results, full_product_results)
