"""The servovalve map as run-time data: checks, the derived inverse tables, the packed vector.

NumPy only (no CasADi): the runtime packs maps with it, the generator writes its layout
into ``generated/birthsim_vmap_layout.h``, the symbolic lookup (:mod:`.valve`) slices by it.

A map is data the generated code reads at run time, not constants compiled into it:
every generated function that reads a map (``valve_flow``, ``valve_voltage``,
``plant_rhs``, ``plant_step``, the controllers) takes the packed vector as its input
``valve_map``, and the C driver passes the plant's map to the plant and the
controller's map to the controller.  So a user's measured map needs no regeneration.

The packed vector (``N`` doubles; ``OFFSET`` and ``HEADER`` name the positions)::

    header, HEADER_N doubles:
      version (1); n_U, n_P, n_S, n_PI (the actual sizes); lookup mode of U, P, S, PI
      (1: uniform grid, index computed; 2: binary search: CasADi's codes, so the C lookup
      does what casadi_interpn did when the map was compiled in); clamp ranges U_lo, U_hi,
      P_lo, P_hi, PI_lo, PI_hi (the ends of the grids: inputs are clamped to them)
    U[U_MAX]                voltage grid (V)
    P[P_MAX]                pressure grid (Pa, absolute)
    Q[P_MAX][U_MAX]         chamber mass flow (kg/s), row i at P[i], the voltage fastest
    S[S_MAX]                inverse's grid of sigma = sgn(s) sqrt|s|, s the normalised flow
    PI[P_MAX]               the inverse's pressure rows (where the valve can fill and exhaust)
    INV[P_MAX][S_MAX]       voltage (V) of sigma S[j] at PI[i], sigma fastest
    QMAX[P_MAX], QMIN[P_MAX]  the largest filling and exhausting flows at PI[i] (kg/s)

The maxima (``U_MAX`` x ``P_MAX``) are fixed when the code is generated; a map with a
coarser or different grid of at most that size needs no regeneration; a larger one is
refused with its size and the bound.  Past the actual sizes each grid continues with its
last step and each table repeats its last entry: the entries are never weighted (the
inputs are clamped to the actual grid first), and the symbolic lookup, which reads the
full arrays, stays exact.
"""
from __future__ import annotations

import hashlib

import numpy as np

VERSION = 1
# Largest grids the generated code accepts: room above the default map's 201 voltages
# x 121 pressures (0.05 V x 0.05 bar), a measured map is usually coarser.
U_MAX = 256
P_MAX = 128
N_SIGMA = 401            # points of the inverse's sigma grid (fixed: derived, not measured)
S_MAX = N_SIGMA

# Checks of a map's values (each error names the value and the bound).
U_SPAN = (0.0, 10.0)     # V: the MPYE set-point range the grid must cover (NOTES 2)
# Pa absolute: 0.1 bar (a near vacuum: lower is a unit slip, bar or MPa) to 20 bar (twice
# the MPYE's 10 bar operating limit)
P_GRID = (1.0e4, 2.0e6)
# kg/s: about 25 times the MPYE-5-M5's choked flow at 7 bar (3.7 g/s, NOTES 2); a larger
# value is a unit slip (g/s, l/min)
Q_ABS_MAX = 0.1

LOOKUP_UNIFORM, LOOKUP_BINARY = 1, 2       # casadi_low's codes ("exact", "binary")

HEADER_FIELDS = ("version", "n_U", "n_P", "n_S", "n_PI", "mode_U", "mode_P", "mode_S", "mode_PI",
                 "U_lo", "U_hi", "P_lo", "P_hi", "PI_lo", "PI_hi", "reserved")
HEADER = {name: i for i, name in enumerate(HEADER_FIELDS)}
HEADER_N = len(HEADER_FIELDS)

BLOCKS = (("U", U_MAX), ("P", P_MAX), ("Q", P_MAX * U_MAX), ("S", S_MAX), ("PI", P_MAX),
          ("INV", P_MAX * S_MAX), ("QMAX", P_MAX), ("QMIN", P_MAX))
OFFSET = {}
_n = HEADER_N
for _name, _size in BLOCKS:
    OFFSET[_name] = _n
    _n += _size
N = _n
SIZE = dict(BLOCKS)
del _n, _name, _size


class ValveMapError(ValueError):
    """A valve map that cannot be used: malformed file, value out of its bound, too large a grid."""


def _fmt(v: float) -> str:
    return f"{v:.6g}"


def check(U, P, Q, source: str = "valve map") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(U, P, Q) as float arrays if they make a usable map; else ValveMapError naming ``source``.

    Q[i, j] is the chamber mass flow at P[i], U[j].  Checks (NOTES 2): sizes (2 to U_MAX
    voltages, 2 to P_MAX pressures), finite values, voltage grid strictly increasing and
    spanning 0-10 V, pressure grid strictly increasing and within P_GRID (Pa, absolute),
    flows within +/- Q_ABS_MAX, each row strictly increasing in the voltage (the
    controllers invert it row by row), and at least two contiguous rows where the valve
    can both fill (flow > 0 at the top voltage) and exhaust (< 0 at the bottom one).
    """
    U, P, Q = (np.asarray(a, dtype=float) for a in (U, P, Q))
    if U.ndim != 1 or P.ndim != 1 or Q.shape != (P.size, U.size):
        raise ValveMapError(f"{source}: flow table is {Q.shape}, expected (pressures, voltages) = "
                            f"{(P.size, U.size)}")
    for what, n, lo, hi in (("voltages", U.size, 2, U_MAX), ("pressures", P.size, 2, P_MAX)):
        if not lo <= n <= hi:
            raise ValveMapError(f"{source}: {n} {what}, must be {lo} to {hi} (the largest grid the generated "
                                f"code accepts: birthsim_models.valve_data)")
    for what, a in (("voltage grid", U), ("pressure grid", P), ("flow table", Q)):
        if not np.all(np.isfinite(a)):
            idx = np.argwhere(~np.isfinite(a))[0]
            raise ValveMapError(f"{source}: {what} has a non-finite value {a[tuple(idx)]} at index {tuple(idx)}")
    for what, g, unit in (("voltage", U, "V"), ("pressure", P, "Pa")):
        d = np.diff(g)
        if np.any(d <= 0):
            j = int(np.argmax(d <= 0))
            raise ValveMapError(f"{source}: {what} grid must be strictly increasing: {_fmt(g[j])} then "
                                f"{_fmt(g[j + 1])} {unit}")
    if U[0] > U_SPAN[0] or U[-1] < U_SPAN[1]:
        raise ValveMapError(f"{source}: voltage grid {_fmt(U[0])}-{_fmt(U[-1])} V must span "
                            f"{_fmt(U_SPAN[0])}-{_fmt(U_SPAN[1])} V")
    if not P[0] >= P_GRID[0]:
        raise ValveMapError(f"{source}: pressure {_fmt(P[0])} Pa is below the bound {_fmt(P_GRID[0])} Pa "
                            f"(absolute pressures in Pa: a value in bar or MPa?)")
    if P[-1] > P_GRID[1]:
        raise ValveMapError(f"{source}: pressure {_fmt(P[-1])} Pa is above the bound {_fmt(P_GRID[1])} Pa "
                            f"(absolute pressures in Pa: a value in kPa, or a gauge offset?)")
    big = np.abs(Q) > Q_ABS_MAX
    if big.any():
        i, j = np.argwhere(big)[0]
        raise ValveMapError(f"{source}: flow {_fmt(Q[i, j])} kg/s at P = {_fmt(P[i])} Pa, U = {_fmt(U[j])} V is "
                            f"beyond +/-{_fmt(Q_ABS_MAX)} kg/s (units: kg/s, not g/s or l/min)")
    dq = np.diff(Q, axis=1)
    if np.any(dq <= 0):
        i, j = np.argwhere(dq <= 0)[0]
        raise ValveMapError(f"{source}: flow not strictly increasing in voltage at P = {_fmt(P[i])} Pa: "
                            f"{_fmt(Q[i, j])} kg/s at {_fmt(U[j])} V, {_fmt(Q[i, j + 1])} kg/s at "
                            f"{_fmt(U[j + 1])} V (NOTES 2: keep a tiny slope in the dead band)")
    ok = (Q[:, 0] < 0) & (Q[:, -1] > 0)
    if ok.sum() < 2:
        raise ValveMapError(f"{source}: {int(ok.sum())} pressure rows where the valve can both fill (flow > 0 at "
                            f"{_fmt(U[-1])} V) and exhaust (< 0 at {_fmt(U[0])} V); at least 2 needed")
    first, last = int(np.argmax(ok)), len(ok) - 1 - int(np.argmax(ok[::-1]))
    if not ok[first:last + 1].all():
        i = first + int(np.argmax(~ok[first:last + 1]))
        raise ValveMapError(f"{source}: the rows where the valve can both fill and exhaust must be contiguous; "
                            f"P = {_fmt(P[i])} Pa between them cannot")
    return U, P, Q


def lookup_mode(grid) -> int:
    """LOOKUP_UNIFORM on a uniform grid (to 1e-9 relative, as the compiled-in map had), else LOOKUP_BINARY."""
    d = np.diff(np.asarray(grid, float))
    return LOOKUP_UNIFORM if np.allclose(d, d[0], rtol=1e-9, atol=0) else LOOKUP_BINARY


class ValveTable:
    """A forward map (U grid, P grid, Q[P, U]) and the inverse tables derived from it.

    The inverse is built row by row (fixed pressure): the flow is strictly increasing in
    the voltage, so it is inverted by linear interpolation, on a grid of the signed
    normalised flow ``s = q / q_max(P)`` (s >= 0) or ``q / |q_min(P)|`` (s < 0), s in
    [-1, 1].  The grid is uniform in ``sigma = sgn(s) sqrt(|s|)``: it is dense where the
    flows are small (slow motion, holding a position), where the voltage changes fastest
    with the flow (the dead band about 5 V); a uniform grid in s put the first cell at
    0.5 % of full flow and left position errors proportional to the velocity.  Rows where
    the valve cannot both fill and exhaust (chamber pressure at or below P_atm, at or above
    P_s) are left out: the inverse clamps the pressure to the rows it has.
    """

    def __init__(self, U_grid, P_grid, Q, source: str = "valve map"):
        self.U, self.P, self.Q = check(U_grid, P_grid, Q, source)
        ok = (self.Q[:, 0] < 0) & (self.Q[:, -1] > 0)
        first, last = int(np.argmax(ok)), len(ok) - 1 - int(np.argmax(ok[::-1]))
        self.inv_P = self.P[first:last + 1]
        self.q_max = self.Q[first:last + 1, -1]
        self.q_min = self.Q[first:last + 1, 0]
        self.sigma = np.linspace(-1.0, 1.0, N_SIGMA)
        s_grid = np.sign(self.sigma) * self.sigma**2
        inv = np.empty((self.inv_P.size, N_SIGMA))
        for k, row in enumerate(self.Q[first:last + 1]):
            q = np.where(s_grid >= 0, s_grid * row[-1], -s_grid * row[0])
            inv[k] = np.interp(q, row, self.U)
        self.inv_U = inv

    def pack(self) -> np.ndarray:
        """The packed vector (module docstring), read-only."""
        v = np.zeros(N)
        h = {"version": VERSION, "n_U": self.U.size, "n_P": self.P.size, "n_S": self.sigma.size,
             "n_PI": self.inv_P.size, "mode_U": lookup_mode(self.U), "mode_P": lookup_mode(self.P),
             "mode_S": lookup_mode(self.sigma), "mode_PI": lookup_mode(self.inv_P),
             "U_lo": self.U[0], "U_hi": self.U[-1], "P_lo": self.P[0], "P_hi": self.P[-1],
             "PI_lo": self.inv_P[0], "PI_hi": self.inv_P[-1], "reserved": 0.0}
        for name, value in h.items():
            v[HEADER[name]] = value
        put = lambda name, a: v.__setitem__(slice(OFFSET[name], OFFSET[name] + a.size), a.reshape(-1))  # noqa
        put("U", _pad_grid(self.U, U_MAX))
        put("P", _pad_grid(self.P, P_MAX))
        put("Q", _pad_table(self.Q, P_MAX, U_MAX))
        put("S", _pad_grid(self.sigma, S_MAX))
        put("PI", _pad_grid(self.inv_P, P_MAX))
        put("INV", _pad_table(self.inv_U, P_MAX, S_MAX))
        put("QMAX", _pad_edge(self.q_max, P_MAX))
        put("QMIN", _pad_edge(self.q_min, P_MAX))
        v.flags.writeable = False
        return v


def _pad_grid(g: np.ndarray, n: int) -> np.ndarray:
    """``g`` continued to ``n`` points with its last step (strictly increasing, never weighted)."""
    step = g[-1] - g[-2]
    return np.concatenate([g, g[-1] + step * np.arange(1, n - g.size + 1)])


def _pad_edge(a: np.ndarray, n: int) -> np.ndarray:
    return np.concatenate([a, np.full(n - a.size, a[-1])])


def _pad_table(t: np.ndarray, rows: int, cols: int) -> np.ndarray:
    t = np.concatenate([t, np.repeat(t[-1:], rows - t.shape[0], axis=0)], axis=0)
    return np.concatenate([t, np.repeat(t[:, -1:], cols - t.shape[1], axis=1)], axis=1)


def unpack(v) -> dict:
    """The header (by name) and the tables at their actual sizes, from a packed vector."""
    v = np.asarray(v, float)
    h = {name: v[i] for name, i in HEADER.items()}
    nU, nP, nS, nPI = (int(h[k]) for k in ("n_U", "n_P", "n_S", "n_PI"))
    blk = lambda name: v[OFFSET[name]:OFFSET[name] + SIZE[name]]  # noqa: E731
    return {"header": h, "U": blk("U")[:nU], "P": blk("P")[:nP],
            "Q": blk("Q").reshape(P_MAX, U_MAX)[:nP, :nU], "S": blk("S")[:nS], "PI": blk("PI")[:nPI],
            "INV": blk("INV").reshape(P_MAX, S_MAX)[:nPI, :nS], "QMAX": blk("QMAX")[:nPI],
            "QMIN": blk("QMIN")[:nPI]}


def check_packed(v, source: str = "valve_map") -> np.ndarray:
    """A packed vector's length, version and sizes (what the C lookup trusts); ValveMapError otherwise."""
    v = np.asarray(v, dtype=float)
    if v.shape != (N,):
        raise ValveMapError(f"{source}: packed valve map has shape {v.shape}, expected ({N},) "
                            f"(birthsim_models.valve_data)")
    if v[HEADER["version"]] != VERSION:
        raise ValveMapError(f"{source}: packed valve map version {v[HEADER['version']]:g}, expected {VERSION}")
    for name, hi in (("n_U", U_MAX), ("n_P", P_MAX), ("n_S", S_MAX), ("n_PI", P_MAX)):
        n = v[HEADER[name]]
        if not (n == int(n) and 2 <= n <= hi):
            raise ValveMapError(f"{source}: packed valve map {name} = {n:g}, must be an integer 2 to {hi}")
    for name in ("mode_U", "mode_P", "mode_S", "mode_PI"):
        if v[HEADER[name]] not in (LOOKUP_UNIFORM, LOOKUP_BINARY):
            raise ValveMapError(f"{source}: packed valve map {name} = {v[HEADER[name]]:g}, must be "
                                f"{LOOKUP_UNIFORM} or {LOOKUP_BINARY}")
    return v


def digest(v) -> str:
    """SHA-256 (hex) of a packed vector's bytes (what the C reads)."""
    return hashlib.sha256(np.ascontiguousarray(v, dtype="<f8").tobytes()).hexdigest()


def c_macros() -> list[str]:
    """The layout as C macros, for ``generated/birthsim_vmap_layout.h``."""
    lines = [f"#define BIRTHSIM_VMAP_N {N}", f"#define BIRTHSIM_VMAP_VERSION {VERSION}",
             f"#define BIRTHSIM_VMAP_U_MAX {U_MAX}", f"#define BIRTHSIM_VMAP_P_MAX {P_MAX}",
             f"#define BIRTHSIM_VMAP_S_MAX {S_MAX}",
             f"#define BIRTHSIM_VMAP_LOOKUP_UNIFORM {LOOKUP_UNIFORM}",
             f"#define BIRTHSIM_VMAP_LOOKUP_BINARY {LOOKUP_BINARY}", "/* header entries */"]
    lines += [f"#define BIRTHSIM_VMAP_H_{name.upper()} {i}" for name, i in HEADER.items()]
    lines.append("/* blocks */")
    lines += [f"#define BIRTHSIM_VMAP_{name} {off}  /* {SIZE[name]} doubles */" for name, off in OFFSET.items()]
    return lines
