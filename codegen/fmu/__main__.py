"""``python -m birthsim_codegen.fmu`` (``make fmu``): build the plant and controller FMUs.

Commands::

    python -m birthsim_codegen.fmu [build] [--out DIR]      # build/fmu/birthsim_{plant,controller}.fmu (FMI 2.0)
                                                            # and build/fmu/fmi3/ (FMI 3.0)
    python -m birthsim_codegen.fmu pack-map MAP.csv OUT.txt  # a valve map for the FMUs' valve_map_file

Needs an up-to-date generated/ (make codegen) and FMPy's FMI headers (make setup).
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from birthsim_models.valve_data import ValveMapError

from . import FMI_VERSIONS, FMUS, pack_map
from .build import OUT, FmuBuildError, build_fmu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m birthsim_codegen.fmu", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd")
    b = sub.add_parser("build", help="build both FMUs (the default)")
    b.add_argument("--out", type=Path, default=OUT, help=f"output folder (default {OUT})")
    pm = sub.add_parser("pack-map", help="pack a valve map file for the FMUs' String parameter valve_map_file")
    pm.add_argument("map", type=Path)
    pm.add_argument("out", type=Path)
    args = ap.parse_args(argv)
    if args.cmd == "pack-map":
        try:
            text = pack_map(args.map)
        except ValveMapError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        args.out.write_text(text)
        print(f"wrote {args.out}")
        return 0
    out = getattr(args, "out", OUT)
    try:
        for version in FMI_VERSIONS:
            for name in FMUS:
                print(f"built {build_fmu(name, version, out)} (FMI {version})")
    except (FmuBuildError, subprocess.CalledProcessError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
