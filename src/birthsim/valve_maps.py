"""Servovalve maps at run time: load a map file for the plant or the controller; draw it (Fig. 5).

(The command line is ``python -m birthsim.valve``, which runs :func:`main`.)

A map is data the generated code reads at run time (``birthsim_models.valve_data``):
:func:`load` reads a map file (format: ``birthsim_codegen.valve_map``), checks it (sizes,
bounds, flow strictly increasing in the voltage on every pressure row: NOTES 2), derives
the inverse tables and packs the vector every generated function that reads a map takes
as its input ``valve_map``.  Each error is one line naming the file, the value and its
bound (:class:`ValveMapError`).  Loads are cached by file (path, size, modification time).

The plant and the controller have a map each: ``python -m birthsim.run --plant-valve-map
FILE --ctl-valve-map FILE``, or the scenario table ``[valves]`` (``plant = "..."``,
``controller = "..."``, relative to the scenario file; sweeps grid them as any scenario
key).  The default is the synthesized map ``data/valve/mpye5_m5_010b_synthetic.csv``.
How to measure a map on a rig: ``docs/valve_maps.md``.

Command line::

    python -m birthsim.valve plot [MAP] [--out FILE]   # Fig. 5 and the inverse (PNG, SVG or PDF)
    python -m birthsim.valve check MAP                 # read, check, print sizes and hash

No CasADi needed.
"""
from __future__ import annotations

import argparse
import functools
import hashlib
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from birthsim_codegen import provenance
from birthsim_codegen import valve_map as _file
from birthsim_models import valve_data
from birthsim_models.valve_data import ValveMapError, ValveTable

from . import inputs

__all__ = ["DEFAULT_MAP", "ValveMap", "ValveMapError", "default", "load", "resolve"]

DEFAULT_MAP = _file.DEFAULT_MAP


@dataclass(frozen=True, eq=False)
class ValveMap:
    """One map file, checked and packed.

    ``path`` (resolved), ``sha256`` (of the file's bytes: the map's content hash; of the
    packed vector for a map made by :meth:`from_arrays`),
    ``table`` (grids, flows and the derived inverse tables), ``vector`` (the packed,
    read-only vector the generated code reads).
    """

    path: Path
    sha256: str
    table: ValveTable = field(repr=False)
    vector: np.ndarray = field(repr=False)

    @property
    def name(self) -> str:
        """The path relative to the repository when it is inside it, else absolute."""
        return provenance.repo_relative(self.path)

    @property
    def is_default(self) -> bool:
        return self.path == DEFAULT_MAP.resolve()

    @classmethod
    def from_arrays(cls, U, P, Q, name: str = "<arrays>") -> "ValveMap":
        """A map from arrays (Q[i, j] at P[i], U[j]; SI units), checked; its ``sha256`` is the
        packed vector's (no file).  For maps computed in Python (identification, studies)."""
        table = ValveTable(U, P, Q, name)
        vector = table.pack()
        return cls(Path(name), valve_data.digest(vector), table, vector)

    def describe(self) -> dict:
        """What a run records: file, content hash, grid sizes and ranges."""
        t = self.table
        return {"file": self.name, "sha256": self.sha256, "voltages": int(t.U.size), "pressures": int(t.P.size),
                "U_range_V": [float(t.U[0]), float(t.U[-1])], "P_range_Pa": [float(t.P[0]), float(t.P[-1])]}


def resolve(path: str | Path | None, base: Path | None = None) -> Path:
    """``path`` resolved against ``base`` (a folder; default the current one); None or "": the default map."""
    if path is None or str(path) == "":
        return DEFAULT_MAP.resolve()
    p = Path(path).expanduser()
    if not p.is_absolute() and base is not None:
        p = Path(base) / p
    return p.resolve()


@functools.lru_cache(maxsize=64)
def _load(path: Path, _size: int, _mtime_ns: int) -> ValveMap:
    data = inputs.read_bytes(path, inputs.VALVE_MAP_MAX, ValveMapError)     # a regular file, capped
    U, P, Q = _file.parse(data, path)                                       # the bytes hashed are those parsed
    table = ValveTable(U, P, Q, str(path))
    return ValveMap(path, hashlib.sha256(data).hexdigest(), table, table.pack())


def load(path: str | Path | None = None, base: Path | None = None) -> ValveMap:
    """The map of a file (relative paths against ``base``); None: the default map.  ValveMapError if unusable."""
    p = resolve(path, base)
    try:
        st = p.stat()
    except OSError as exc:
        raise ValveMapError(f"{p}: cannot read valve map: {exc.strerror or exc}") from None
    if not p.is_file():                 # a device, a FIFO, a folder: refused (one line) before a byte is read
        return _load.__wrapped__(p, st.st_size, st.st_mtime_ns)
    return _load(p, st.st_size, st.st_mtime_ns)


def default() -> ValveMap:
    """The synthesized map (``data/valve/mpye5_m5_010b_synthetic.csv``, ``make valve-map``)."""
    return load(None)


# ----------------------------------------------------------------------------- Fig. 5

def plot(vmap: ValveMap, out: Path, pressures=None) -> Path:
    """Fig. 5 (chamber flow against voltage, one curve per pressure) and the inverse (voltage
    against the requested flow, saturated) in one figure, written to ``out``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = vmap.table
    if pressures is None:      # every whole bar + 0.5 inside the inverse's rows (at its ends it clamps)
        bars = np.arange(np.floor(t.inv_P[0] / 1e5) + 0.5, t.inv_P[-1] / 1e5, 1.0)
        bars = bars[bars * 1e5 >= t.inv_P[0]]
        pressures = bars * 1e5 if bars.size >= 3 else np.linspace(t.inv_P[0], t.inv_P[-1], 6)
    pressures = np.asarray(pressures, float)
    u = np.linspace(t.U[0], t.U[-1], 801)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12.5, 5.0), layout="constrained")
    cmap = plt.get_cmap("viridis")
    for k, p in enumerate(pressures):
        colour = cmap(k / max(len(pressures) - 1, 1))
        label = f"{p / 1e5:.2f} bar"
        q = _flow(t, u, p)
        ax1.plot(u, q * 1e3, color=colour, label=label)
        qmax, qmin = _limits(t, p)
        qr = np.linspace(1.15 * qmin, 1.15 * qmax, 801)       # beyond what the valve delivers: saturated
        ax2.plot(qr * 1e3, _voltage(t, qr, p), color=colour, label=label)
    ax1.axhline(0.0, color="0.6", lw=0.6)
    ax1.axvline(5.0, color="0.6", lw=0.6, ls=":")
    ax1.set(xlabel="set-point voltage U (V)", ylabel="chamber mass flow q_m (g/s)",
            title="forward map (Fig. 5): flow into the chamber")
    ax2.axvline(0.0, color="0.6", lw=0.6)
    ax2.axhline(5.0, color="0.6", lw=0.6, ls=":")
    ax2.set(xlabel="requested chamber mass flow q_m (g/s)", ylabel="set-point voltage U (V)",
            title="inverse map (the controllers'), saturated")
    for ax in (ax1, ax2):
        ax.grid(True, lw=0.4, alpha=0.5)
    ax2.legend(title="chamber pressure (abs.)", loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)
    fig.suptitle(f"valve map {vmap.name} ({t.P.size} pressures x {t.U.size} voltages, "
                 f"sha256 {vmap.sha256[:12]})", fontsize=10)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out


def _interp_row(grid, table, p):
    """The table's row at pressure p (linear between rows, clamped), as the lookup does."""
    p = min(max(p, grid[0]), grid[-1])
    i = int(np.clip(np.searchsorted(grid, p, side="right") - 1, 0, grid.size - 2))
    a = (p - grid[i]) / (grid[i + 1] - grid[i])
    return (1 - a) * table[i] + a * table[i + 1]


def _flow(t: ValveTable, u, p):
    return np.interp(np.clip(u, t.U[0], t.U[-1]), t.U, _interp_row(t.P, t.Q, p))


def _limits(t: ValveTable, p):
    return float(_interp_row(t.inv_P, t.q_max, p)), float(_interp_row(t.inv_P, t.q_min, p))


def _voltage(t: ValveTable, q, p):
    qmax, qmin = _limits(t, p)
    s = np.clip(np.where(q >= 0, q / qmax, q / -qmin), -1.0, 1.0)
    return np.interp(np.sign(s) * np.sqrt(np.abs(s)), t.sigma, _interp_row(t.inv_P, t.inv_U, p))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m birthsim.valve", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    pl = sub.add_parser("plot", help="draw Fig. 5 (flow vs voltage per pressure) and the inverse")
    pl.add_argument("map", nargs="?", default=None, help="map file (default: the synthesized map)")
    pl.add_argument("--out", type=Path, default=None,
                    help="figure file, .png, .svg or .pdf (default: runs/valve/<map name>.png)")
    pl.add_argument("--pressure", type=float, action="append", metavar="BAR",
                    help="draw this absolute pressure in bar (repeatable; default: 1.5, 2.5, ... bar over the grid)")
    ck = sub.add_parser("check", help="read and check a map, print its sizes and content hash")
    ck.add_argument("map")
    args = ap.parse_args(argv)
    try:
        vmap = load(args.map)
    except ValveMapError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.cmd == "check":
        t = vmap.table
        print(f"{vmap.name}: ok, {t.P.size} pressures ({t.P[0]:g}-{t.P[-1]:g} Pa) x {t.U.size} voltages "
              f"({t.U[0]:g}-{t.U[-1]:g} V), inverse on {t.inv_P.size} rows; flow {t.Q.min() * 1e3:.4g} to "
              f"{t.Q.max() * 1e3:.4g} g/s; sha256 {vmap.sha256}")
        return 0
    out = args.out or provenance.REPO / "runs" / "valve" / f"{vmap.path.stem}.png"
    if out.suffix.lower() not in (".png", ".svg", ".pdf"):
        print(f"error: --out {out}: the figure format must be .png, .svg or .pdf", file=sys.stderr)
        return 2
    pressures = None if not args.pressure else [b * 1e5 for b in args.pressure]
    print(f"wrote {plot(vmap, out, pressures)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
