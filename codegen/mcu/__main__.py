"""``python -m birthsim_codegen.mcu`` moved to ``python -m birthsim.mcu`` (``make mcu``): the command line
records host closed-loop runs before it builds, and running the simulator is the runtime's (this package
imports nothing of it: tests/test_layering.py).  This entry point says so in one line and exits 2."""
from __future__ import annotations

import sys


def main(argv=None) -> int:
    args = " ".join(sys.argv[1:] if argv is None else argv)
    print(f"python -m birthsim_codegen.mcu is now python -m birthsim.mcu{' ' + args if args else ''} "
          f"(it records host runs: the runtime's; docs/deploy.md, Microcontroller)", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
