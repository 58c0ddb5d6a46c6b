"""Audit of the paper's printed equations: where they agree with what the paper's
own stated models imply, and where they do not.

Modules, one job each:

- :mod:`.notation`: the paper's notation as SymPy symbols;
- :mod:`.paper_forms`: the printed equations, typed once as printed (with the readings of
  garbled text);
- :mod:`.derivations`: SymPy re-derivations from the stated models, and the exact zero test;
- :mod:`.engine`: the comparison engine (symbolic and numeric, seeded);
- :mod:`.space`, :mod:`.scenario`: admissible random points; the tracking scenario of 7.1;
- :mod:`.product`: the product's CasADi functions as numerical references;
- :mod:`.catalogue`: the checks, equation by equation;
- :mod:`.report`: report.json and report.md.

``birthsim.audit.run()`` runs everything; ``python -m birthsim.verify`` writes the report.
"""
from __future__ import annotations

from dataclasses import dataclass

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

    @property
    def failed(self) -> list:
        """The checks that could not run (their error is in the report)."""
        return [r for r in self.results + self.product_results if r.error]


def make_engine(n_points: int = DEFAULT_POINTS, seed: int = DEFAULT_SEED):
    """The engine with the admissible space, Table 3's parameters and the tracking scenario."""
    from . import derivations, engine, notation, scenario, space
    return engine.Engine(derivations.is_zero, space.draw, notation.PARAM_VALUES, n_points=n_points, seed=seed,
                         scenario=scenario.tracking(), scenario_label=scenario.LABEL, scenario_time=notation.t)


def run(forms=None, ids=None, n_points: int = DEFAULT_POINTS, seed: int = DEFAULT_SEED, product: bool = True,
        method: str | None = None) -> AuditResult:
    """Run the checks (all, or ``ids``) for the printed forms ``forms`` (default: the paper's)."""
    from . import catalogue, paper_forms
    eng = make_engine(n_points, seed)
    cat = catalogue.Catalogue(forms or paper_forms.FORMS)
    results = [eng.run(c, method) for c in cat.checks(ids)]
    product_results = [eng.run(c) for c in catalogue.product_checks()] if product else []
    settings = {"paper": PAPER, "seed": seed, "n_points": n_points}
    return AuditResult(results, product_results, paper_forms.REMARKS, settings)
