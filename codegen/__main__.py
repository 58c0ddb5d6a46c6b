"""``python -m birthsim_codegen`` (``make codegen``): generate C into generated/ and build it.

Options: ``--valve-map FILE`` (default: the synthetic MPYE map in data/valve/),
``--no-build`` (emit only), ``--check`` (render in memory and fail if it differs from
generated/: the determinism check).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from . import build, emit, provenance, valve_map


def _check(out: Path, map_path: Path) -> int:
    files = emit.render(map_path)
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
    ap.add_argument("--valve-map", type=Path, default=valve_map.DEFAULT_MAP,
                    help="valve characterization map file (format: see birthsim_codegen.valve_map)")
    ap.add_argument("--out", type=Path, default=provenance.GENERATED, help="output folder (default: generated/)")
    ap.add_argument("--no-build", action="store_true", help="emit C only, do not compile")
    ap.add_argument("--check", action="store_true", help="regenerate in memory and compare with --out")
    args = ap.parse_args(argv)
    try:
        from birthsim_models.valve import ValveTable
        U, P, Q = valve_map.read(args.valve_map)
        try:
            ValveTable(U, P, Q)                 # the controllers' inverse needs rows that fill and exhaust
        except ValueError as exc:
            raise valve_map.ValveMapError(f"{args.valve_map}: {exc}") from None
    except valve_map.ValveMapError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.check:
        return _check(args.out, args.valve_map)
    t0 = time.perf_counter()
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"error: --out {args.out}: cannot create the folder: {exc.strerror or exc}", file=sys.stderr)
        return 2
    manifest = emit.generate(args.out, args.valve_map)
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
