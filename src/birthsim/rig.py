"""``python -m birthsim.rig``: the simulated rig as a UDP I/O target (see :mod:`birthsim.rt.rig_server`)."""
import sys

from .rt.rig_server import main

if __name__ == "__main__":
    sys.exit(main())
