"""``python -m birthsim.rig``: the simulated rig as a UDP I/O target (see :mod:`birthsim.rt.rig`)."""
import sys

from .rt.rig import main

if __name__ == "__main__":
    sys.exit(main())
