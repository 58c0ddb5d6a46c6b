"""``python -m birthsim_codegen`` (``make codegen``): generate C into generated/ and build it.

Options: ``--no-build`` (emit only), ``--check`` (render in memory and fail if it differs
from generated/: the determinism check).  No valve map: maps are run-time data, chosen
per run (``python -m birthsim.run --plant-valve-map FILE --ctl-valve-map FILE``).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from . import build, emit, provenance


def _check(out: Path) -> int:
    files = emit.render()
    differ = sorted(n for n, text in files.items()
                    if not (out / n).is_file() or (out / n).read_text() != text)
    if differ:
        print(f"generated/ differs from a fresh generation: {differ}; run make codegen", file=sys.stderr)
        return 1
    print(f"generated/ is up to date ({len(files)} files)")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m birthsim_codegen", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=provenance.GENERATED, help="output folder (default: generated/)")
    ap.add_argument("--no-build", action="store_true", help="emit C only, do not compile")
    ap.add_argument("--check", action="store_true", help="regenerate in memory and compare with --out")
    args = ap.parse_args(argv)
    if args.check:
        return _check(args.out)
    t0 = time.perf_counter()
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"error: --out {args.out}: cannot create the folder: {exc.strerror or exc}", file=sys.stderr)
        return 2
    manifest = emit.generate(args.out)
    t1 = time.perf_counter()
    size = sum((args.out / s).stat().st_size for s in manifest["sources"])
    print(f"emitted {len(manifest['functions'])} functions into {args.out} "
          f"({size / 1e6:.2f} MB of C) in {t1 - t0:.1f} s; hash {manifest['content_hash'][:16]}")
    if not args.no_build:
        lib = build.compile_library(args.out, manifest)
        print(f"compiled {lib} in {time.perf_counter() - t1:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
