"""``python -m birthsim.rtlog``: summarise a tick log, or convert it to .npz (see :mod:`birthsim.rt.ticklog`)."""
import sys

from .rt.ticklog import main

if __name__ == "__main__":
    sys.exit(main())
