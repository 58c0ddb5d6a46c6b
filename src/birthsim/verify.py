"""``python -m birthsim.verify [--out DIR]``: audit the paper's printed equations (``make verify``).

Writes ``report.md`` (a table: equation, status, method, largest difference, note) and
``report.json`` (``{"equations": [{"id", "status", "method", "max_rel_err", "note"}, ...], ...}``)
into DIR, with a last section for the full-model design's claims (``models/backstepping_full.py``,
not in the paper; ids ``full.*``, key ``full_design``), checked the same way.  The Lyapunov checks
(eqs. 33-56, ``full.lyapunov``) prove their rates along the nominal control model with the Coulomb
direction held and continuous controls, nothing about the plant: the rate of V along the
implemented loop is measured by ``python -m birthsim.audit.lyapunov_run``.  The paper
disagreeing with its own models is a finding, not a failure: the exit status is non-zero only if a
check could not run.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from . import audit
from .errors import OutputError, output_dir

POINTS_MAX = 100_000   # random points per comparison: the default is a few hundred; more is a typo  [own]


# min: the whole audit's wall time, `make verify` on the 2-core test machine with its cores shared by other
# jobs (load average 8-10; 63 s of CPU time): README, "How long"
VERIFY_MINUTES = 5.5


class _Progress:
    """A line on stderr per check on a terminal (redrawn in place); elsewhere one per section's end and
    every :data:`EVERY_CHECKS` checks."""

    EVERY_CHECKS = 10   # off a terminal: a line every 10 checks (a check takes 1-30 s)  [own]

    def __init__(self, t0: float):
        self.t0, self.tty = t0, sys.stderr.isatty()

    def __call__(self, section: str, done: int, total: int, check_id: str) -> None:
        line = f"verify: {section}: {done}/{total} checks ({check_id}), {time.perf_counter() - self.t0:.0f} s elapsed"
        if self.tty:
            sys.stderr.write(f"\r{line:100s}" + ("\n" if done == total else ""))
        elif done == total or done % self.EVERY_CHECKS == 0:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m birthsim.verify", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("runs/verify"), help="output folder (default: runs/verify)")
    ap.add_argument("--points", type=int, default=audit.DEFAULT_POINTS,
                    help=f"random points per numerical comparison (default {audit.DEFAULT_POINTS})")
    ap.add_argument("--seed", type=int, default=audit.DEFAULT_SEED, help="seed of the random points")
    ap.add_argument("--only", nargs="+", metavar="ID",
                    help="run only these checks (e.g. eq52 appA full.lyapunov); the full-model section runs only if "
                         "one of its checks (full.*) is named")
    ap.add_argument("--no-product", action="store_true", help="skip the cross-check of the product's functions")
    ap.add_argument("--no-full", action="store_true", help="skip the full-model design's section")
    ap.add_argument("--method", choices=("symbolic", "numeric"),
                    help="use this method for every check (default: each check's own; numeric compares with the "
                         "product's functions where the derivation has a twin there)")
    args = ap.parse_args(argv)
    for flag, v, lo, hi in (("--points", args.points, 10, POINTS_MAX), ("--seed", args.seed, 0, 2**63 - 1)):
        if not lo <= v <= hi:
            print(f"error: {flag} {v} is outside [{lo}, {hi}]", file=sys.stderr)
            return 2
    try:
        output_dir(args.out)
    except OutputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        from .audit import catalogue, full_catalogue, report
        known = catalogue.ORDER + full_catalogue.FULL_ORDER
        unknown = sorted(set(args.only or ()) - set(known))
        if unknown:
            ap.error(f"unknown check id(s) {unknown}; known: {' '.join(known)}")
        print(f"verify: auditing the paper's printed equations (all of them: up to about {VERIFY_MINUTES:g} min on "
              f"a busy 2-core machine, README 'How long')", file=sys.stderr, flush=True)
        res = audit.run(ids=args.only, n_points=args.points, seed=args.seed, product=not args.no_product,
                        method=args.method, full=False if args.no_full else None, progress=_Progress(t0))
        rep = report.write(args.out, res.results, res.product_results, res.remarks, res.settings,
                           res.full_results, res.full_product_results)
    except Exception as exc:            # the verifier itself failed
        print(f"verify: the audit failed to run: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    counts = {s: sum(1 for e in rep["equations"] if e["status"] == s) for s in report.STATUSES}
    print(f"{len(rep['equations'])} equations: {counts['agree']} agree, {counts['disagree']} disagree, "
          f"{counts['inconclusive']} inconclusive; {len(rep['product_checks'])} product cross-checks "
          f"({sum(1 for e in rep['product_checks'] if e['status'] != 'agree')} not agreeing); "
          f"{args.out / 'report.md'} in {time.perf_counter() - t0:.1f} s")
    if rep["full_design"]:
        full = {s: sum(1 for e in rep["full_design"] if e["status"] == s) for s in report.STATUSES}
        print(f"full-model design: {len(rep['full_design'])} claims: {full['agree']} agree, {full['disagree']} "
              f"disagree, {full['inconclusive']} inconclusive; {len(rep['full_design_product_checks'])} product "
              f"cross-checks ({sum(1 for e in rep['full_design_product_checks'] if e['status'] != 'agree')} not "
              f"agreeing)")
    for e in rep["equations"] + rep["full_design"]:
        if e["status"] == "disagree":
            print(f"  {e['id']:6s} disagree")
    if res.failed:
        for r in res.failed:
            print(f"verify: check {r.id} failed to run: {r.error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
