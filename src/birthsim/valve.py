"""``python -m birthsim.valve plot [MAP] [--out FILE]`` or ``check MAP``: see :mod:`birthsim.valve_maps`."""
import sys

from .valve_maps import main

if __name__ == "__main__":
    sys.exit(main())
