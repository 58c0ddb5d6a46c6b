"""Reading a robot file (``robots/NAME.toml``): the TOML, and the valve maps it names.

The schema and the validation are :mod:`birthsim_models.robot` (a robot is data: pure, no I/O); this
module reads.  It lives in the generator's package because the generator is the first to need a robot
file (``make codegen ROBOT=...``, issue 24 section 3, builds the models from it before any library
exists) and the runtime may import the generator's pure modules (``birthsim`` already imports
``birthsim_codegen.provenance`` and ``.valve_map``) while the generator imports nothing of the runtime
(tests/test_layering.py): so one reader serves both.  The valve maps are read by
:func:`birthsim_codegen.valve_map.read`, the reader of today's run-time map format.

Command line::

    python -m birthsim_codegen.robot_file --doc > docs/robots.md     # the format reference
    python -m birthsim_codegen.robot_file --check robots/birthsim.toml robots/cylinder_1dof.toml

``--check`` prints one line per file (its robot, or the one-line refusal) and exits 1 if any is refused.
"""
from __future__ import annotations

import argparse
import os
import stat
import sys
import tomllib
from pathlib import Path

from birthsim_models import valve_data
from birthsim_models.robot import Robot, RobotFileError, render_doc, validate

from . import provenance, valve_map

ROBOTS = provenance.REPO / "robots"
# bytes: the largest robot file read (a robot of tens of bodies and cylinders is a few tens of KB)  [own]
ROBOT_FILE_MAX = 1 << 20


def resolve(robot: str | Path) -> Path:
    """A robot's file: a name (``birthsim``) is ``robots/NAME.toml``; anything with a folder or a suffix a path."""
    s = str(robot)
    if os.sep not in s and "/" not in s and not s.endswith(".toml"):
        return ROBOTS / f"{s}.toml"
    return Path(robot)


def read(path: str | Path) -> dict:
    """The tables of a robot file: a regular UTF-8 file of at most :data:`ROBOT_FILE_MAX` bytes, valid TOML;
    RobotFileError of one line naming the file otherwise."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise RobotFileError(f"{path}: cannot read robot file: {exc.strerror or exc}") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        raise RobotFileError(f"{path}: a robot file must be a regular file; this is not one")
    with os.fdopen(fd, "rb") as f:
        data = f.read(ROBOT_FILE_MAX + 1)
    if len(data) > ROBOT_FILE_MAX:
        raise RobotFileError(f"{path}: above the cap of {ROBOT_FILE_MAX} bytes for a robot file "
                             f"(birthsim_codegen.robot_file.ROBOT_FILE_MAX)")
    try:
        return tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise RobotFileError(f"{path}: a robot file must be UTF-8 text; byte at offset {exc.start} is not") from None
    except tomllib.TOMLDecodeError as exc:
        raise RobotFileError(f"{path}: not TOML: {exc}") from None


def map_file(robot_path: Path, name: str) -> Path:
    """A valve map named in a robot file: relative to the robot file's folder (or absolute)."""
    p = Path(name)
    return p if p.is_absolute() else Path(robot_path).parent / p


def valve_tables(r: Robot, robot: str | Path) -> dict:
    """{map name: packed table} of the valve maps the robot ``r`` (read from ``robot``, a name or a path) names,
    each read once (the packed vector :func:`birthsim_models.robot_plant.build` takes as ``maps``)."""
    path, out = resolve(robot), {}
    for v in r.valves.values():
        for key in ("map", "map_p", "map_n"):
            if key in v and v[key] not in out:
                U, P, Q = valve_map.read(map_file(path, v[key]))
                out[v[key]] = valve_data.ValveTable(U, P, Q).pack()
    return out


def load(robot: str | Path, check_maps: bool = True) -> Robot:
    """The validated :class:`Robot` of a name or a path (``check_maps``: read each valve map and check that its
    pressure rows reach from P_atm to the supply pressure)."""
    path = resolve(robot)
    cache: dict = {}

    def pressures(name):
        f = map_file(path, name)
        if f not in cache:
            _, P, _ = valve_map.read(f)
            cache[f] = (float(P[0]), float(P[-1]))
        return cache[f]

    return validate(read(path), str(path), pressures if check_maps else None)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m birthsim_codegen.robot_file", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--doc", action="store_true", help="print the format reference (docs/robots.md)")
    g.add_argument("--check", nargs="+", metavar="FILE", help="validate robot files (names or paths)")
    a = ap.parse_args(argv)
    if a.doc:
        sys.stdout.write(render_doc())
        return 0
    bad = 0
    for f in a.check:
        try:
            r = load(f)
        except RobotFileError as exc:
            print(exc)
            bad += 1
            continue
        print(f"{resolve(f)}: robot {r.name!r}: {len(r.bodies)} bodies, {len(r.joints)} joints "
              f"({', '.join(r.coordinates())}), {len(r.cylinders)} cylinders, {len(r.valves)} valves, "
              f"{len(r.sensors)} sensors, task {r.task['point']} ({', '.join(r.task['coordinates'])})")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
