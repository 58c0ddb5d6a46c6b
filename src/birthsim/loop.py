"""``python -m birthsim.loop``: the real-time control loop (see :mod:`birthsim.rt.control_loop`)."""
import sys

from .rt.control_loop import main

if __name__ == "__main__":
    sys.exit(main())
