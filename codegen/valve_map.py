"""The servovalve map file: its format, reader, writer, and the synthesis that writes it.

Format (plain text, comma separated, ``#`` starts a comment line)::

    # birthsim valve map v1
    # <free comment lines: origin, date, conditions>
    P_Pa\\U_V,0.00,0.05,...,10.00          <- header: the voltage grid (V), strictly increasing
    50000,-3.1e-3,...                       <- one row per chamber pressure (Pa absolute),
    55000,...                                  strictly increasing; values: chamber mass flow
                                               (kg/s), positive entering the chamber

The first line must be ``# birthsim valve map v1``.  For every pressure row the flow must
increase strictly with the voltage (the controllers invert it row by row); the other
checks (sizes, bounds) are :func:`birthsim_models.valve_data.check`'s.  A map is run-time
data: a measured map of a user's own valves in this format is used per run, for the plant
and the controller apart (``python -m birthsim.run --plant-valve-map FILE --ctl-valve-map
FILE``, scenario table ``[valves]``), with no regeneration; ``docs/valve_maps.md`` says how
to measure one.

``python -m birthsim_codegen.valve_map [--out FILE]`` (``make valve-map``) synthesizes the
default map from the model of NOTES 2 (:func:`birthsim_models.valve.synthetic_flow`).
"""
from __future__ import annotations

import argparse
import os
import stat
import sys
from pathlib import Path

import numpy as np

from birthsim_models.valve_data import ValveMapError, check

__all__ = ["DEFAULT_MAP", "MAGIC", "MAX_BYTES", "ValveMapError", "parse", "read", "read_bytes", "synthesis_grid",
           "synthesize", "write"]

MAGIC = "# birthsim valve map v1"
HEADER0 = "P_Pa\\U_V"
DEFAULT_MAP = Path(__file__).resolve().parent.parent / "data" / "valve" / "mpye5_m5_010b_synthetic.csv"

# Synthesis grid (NOTES 2): 0-10 V by 0.05 V, 1-7 bar absolute by 0.05 bar, the range of
# Fig. 5.  Below P_atm the exhausting edge would fill the chamber and the flow would
# decrease with the voltage (no inverse), so the map starts at P_atm; the plant holds the
# flow of the nearest row outside the grid.
U_STEP, P_STEP = 0.05, 0.05e5      # V, Pa

# bytes: the largest map file read.  The largest map the generated code takes (U_MAX x P_MAX = 256 x
# 128 flows, birthsim_models.valve_data) at 25 characters a value is 0.8 MB; the synthesized maps are
# 0.34-0.40 MB.  The runtime reads maps through birthsim.inputs with this cap (VALVE_MAP_MAX)  [own]
MAX_BYTES = 4 << 20


def synthesis_grid(V: dict):
    """(U_grid, P_grid): 0-10 V and P_atm-P_s of the synthesis parameters ``V``."""
    U = np.round(np.arange(0.0, 10.0 + U_STEP / 2, U_STEP), 10)
    n_p = int(round((V["P_s"] - V["P_atm"]) / P_STEP)) + 1
    return U, np.round(np.linspace(V["P_atm"], V["P_s"], n_p), 6)


def read_bytes(path: str | Path) -> bytes:
    """The bytes of a map file: a regular file (a device, a FIFO or a folder is refused before a byte is
    read) of at most :data:`MAX_BYTES`; ValveMapError of one line naming the file and the bound.

    The same checks as the runtime's ``birthsim.inputs`` (which this package cannot import)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise ValveMapError(f"{path}: cannot read valve map: {exc.strerror or exc}") from None
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        os.close(fd)
        kind = next((k for t, k in ((stat.S_ISDIR, "a folder"), (stat.S_ISCHR, "a character device"),
                                     (stat.S_ISFIFO, "a FIFO (named pipe)")) if t(st.st_mode)), "not one")
        raise ValveMapError(f"{path}: a valve map must be a regular file; this is {kind}")
    with os.fdopen(fd, "rb") as f:
        data = f.read(MAX_BYTES + 1) if st.st_size <= MAX_BYTES else b""
    if len(data) > MAX_BYTES or st.st_size > MAX_BYTES:
        raise ValveMapError(f"{path}: {max(len(data), st.st_size)} bytes is above the cap of {MAX_BYTES >> 20} MiB "
                            f"({MAX_BYTES} bytes) for a valve map (birthsim_codegen.valve_map.MAX_BYTES)")
    return data


def read(path: str | Path):
    """(U_grid, P_grid, Q) from a map file, Q[i, j] at P_grid[i], U_grid[j]; strict checks.

    Every error is a :class:`ValveMapError` of one line naming the file (and the line or the
    value and its bound): not a regular file, above :data:`MAX_BYTES`, not UTF-8 text, or a
    malformed map (:func:`parse`)."""
    path = Path(path)
    return parse(read_bytes(path), path)


def parse(data: bytes, path: str | Path):
    """(U_grid, P_grid, Q) from the bytes of a map file named ``path`` (in messages); see :func:`read`."""
    nul = data.find(b"\0")
    try:
        if nul >= 0:
            raise ValueError(f"a NUL byte at offset {nul}")
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValveMapError(f"{path}: a valve map must be UTF-8 text; byte 0x{data[exc.start]:02x} at offset "
                            f"{exc.start} is not") from None
    except ValueError as exc:
        raise ValveMapError(f"{path}: a valve map must be text; this one is binary ({exc})") from None
    lines = text.splitlines()
    if not lines or lines[0].strip() != MAGIC:
        raise ValveMapError(f"{path}:1: first line must be {MAGIC!r}")
    body = [(n, ln) for n, ln in enumerate(lines, start=1) if ln.strip() and not ln.lstrip().startswith("#")]
    if len(body) < 3:
        raise ValveMapError(f"{path}: needs a header line and at least two pressure rows")
    n0, head = body[0]
    cells = [c.strip() for c in head.split(",")]
    if cells[0] != HEADER0:
        raise ValveMapError(f"{path}:{n0}: header must start with {HEADER0!r}, got {cells[0]!r}")
    try:
        U = np.array([float(c) for c in cells[1:]])
    except ValueError as exc:
        raise ValveMapError(f"{path}:{n0}: voltage grid: {exc}") from None
    if U.size < 2 or not np.all(np.isfinite(U)):
        raise ValveMapError(f"{path}:{n0}: voltage grid must hold at least two finite voltages, got {U.size}")
    P, rows = [], []
    for n, ln in body[1:]:
        cells = [c.strip() for c in ln.split(",")]
        if len(cells) != U.size + 1:
            raise ValveMapError(f"{path}:{n}: {len(cells) - 1} flow values, expected {U.size}")
        try:
            vals = [float(c) for c in cells]
        except ValueError as exc:
            raise ValveMapError(f"{path}:{n}: {exc}") from None
        if not np.all(np.isfinite(vals)):
            raise ValveMapError(f"{path}:{n}: non-finite value")
        P.append(vals[0])
        rows.append(vals[1:])
    return check(U, np.array(P), np.array(rows), str(path))


def write(path: str | Path, U, P, Q, comments: list[str]) -> None:
    """Write a map file (deterministic text: pressures to 0.1 Pa, or exactly where that would round
    them; voltages to 0.1 mV; flows to 10 significant digits)."""
    out = [MAGIC] + [f"# {c}" for c in comments]
    out.append(",".join([HEADER0] + [f"{u:.4f}" for u in U]))
    for p, row in zip(P, Q, strict=True):
        ptext = f"{p:.1f}" if float(f"{p:.1f}") == p else repr(float(p))    # exact: no two rows alike
        out.append(",".join([ptext] + [f"{q:.9e}" for q in row]))
    Path(path).write_text("\n".join(out) + "\n")


def synthesize(out: Path = DEFAULT_MAP, overrides: dict | None = None) -> Path:
    """Write the synthetic map of the synthesis parameters (``params.VALVE_SYNTH``, with ``overrides``)."""
    from birthsim_models import params, valve

    V = {q.name: q.default for q in params.VALVE_SYNTH}
    for name, v in (overrides or {}).items():
        q = next((q for q in params.VALVE_SYNTH if q.name == name), None)
        if q is None:
            raise ValveMapError(f"--set {name}: not a synthesis parameter; known: "
                                + ", ".join(q.name for q in params.VALVE_SYNTH))
        V[name] = q.check(v)
    U_GRID, P_GRID = synthesis_grid(V)
    Q = valve.synthesize_table(U_GRID, P_GRID, V)
    comments = [
        "Festo MPYE-5-M5-010-B, synthetic: ISO 6358 edges (NOTES 2) with Festo's opening curve,",
        "mirrored about 5 V, and a leak conductance per edge; generated by make valve-map.",
        "Parameters: " + ", ".join(f"{k}={v:g}" for k, v in V.items()),
        "Rows: chamber pressure in Pa (absolute); columns: set-point voltage in V;",
        "values: chamber mass flow in kg/s, positive entering the chamber.",
    ]
    out.parent.mkdir(parents=True, exist_ok=True)
    write(out, U_GRID, P_GRID, Q, comments)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m birthsim_codegen.valve_map", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=DEFAULT_MAP, help="map file to write (default: %(default)s)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a synthesis parameter other than its default, e.g. --set P_s=6e5 (a 6 bar abs supply)")
    args = ap.parse_args(argv)
    try:
        over = {}
        for item in args.set:
            name, sep, value = item.partition("=")
            if not sep:
                raise ValveMapError(f"--set {item!r}: expected NAME=VALUE")
            try:
                over[name.strip()] = float(value)
            except ValueError:
                raise ValveMapError(f"--set {item!r}: {value!r} is not a number") from None
        path = synthesize(args.out, over)
    except (ValveMapError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    U, P, Q = read(path)
    print(f"wrote {path}: {P.size} pressures x {U.size} voltages, "
          f"flow {Q.min() * 1e3:.3f} .. {Q.max() * 1e3:.3f} g/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
