"""``python -m birthsim.loop``: the real-time control loop (see :mod:`birthsim.rt.loop`)."""
import sys

from .rt.loop import main

if __name__ == "__main__":
    sys.exit(main())
