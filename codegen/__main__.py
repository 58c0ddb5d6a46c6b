"""``python -m birthsim_codegen`` (``make codegen``): generate C into generated/ and build it.

Options: ``--valve-map FILE`` (default: the synthetic MPYE map in data/valve/),
``--no-build`` (emit only), ``--check`` (emit to a temporary folder and fail if it differs
from generated/: the determinism check).
"""
from __future__ import annotations

import argparse
import filecmp
import sys
import tempfile
import time
from pathlib import Path

from birthsim import provenance

from . import build, emit, valve_map


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m birthsim_codegen", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--valve-map", type=Path, default=valve_map.DEFAULT_MAP,
                    help="valve characterization map file (format: see birthsim_codegen.valve_map)")
    ap.add_argument("--out", type=Path, default=provenance.GENERATED, help="output folder (default: generated/)")
    ap.add_argument("--no-build", action="store_true", help="emit C only, do not compile")
    ap.add_argument("--check", action="store_true", help="regenerate to a temporary folder and compare")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if args.check:
        with tempfile.TemporaryDirectory() as tmp:
            emit.generate(Path(tmp), args.valve_map)
            names = sorted(p.name for p in Path(tmp).iterdir())
            _, mismatch, errors = filecmp.cmpfiles(tmp, args.out, names, shallow=False)
        if mismatch or errors:
            print(f"generated/ differs from a fresh generation: {mismatch + errors}; run make codegen",
                  file=sys.stderr)
            return 1
        print(f"generated/ is up to date ({len(names)} files)")
        return 0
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
