"""Your own trajectories: a reference from samples (a CSV or NPZ file, or Python arrays), smoothed
and differentiated for the controllers, and the capacity bound every reference is checked against.

Samples
-------
Columns (CSV: a header row naming them, comma-separated, ``#`` starts a comment; NPZ: one
1-D array per name; Python: :meth:`FileReference.from_arrays`):

============  =====  ==========================================================================
``t``         s      sample times, strictly increasing; the run's t = 0 is the samples' t = 0
``x_c``       m      x_cd, the end-effector reference along x
``y_c``       m      y_cd
``K_pneud1``  N/m    optional, with ``K_pneud2`` (both or neither): the pneumatic stiffness references
``K_pneud2``  N/m
============  =====  ==========================================================================

The samples must cover the run, ``t[0] <= 0`` and ``t[-1] >=`` the last control instant;
other names are refused (a typo such as ``xc`` would otherwise be silently ignored).

Smoothing and differentiation
-----------------------------
The backstepping laws need x_cd, y_cd and their first three time derivatives (the joint
references of eq. 22 follow by the IKM and the chain rule, ``models/reference_jet.py``),
and K_pneud with its first derivative (eqs. 36, 52).  From samples:

1. **Resampling** onto the control grid t_k = k dt_control, exact at the samples: x_c, y_c by
   a cubic interpolating spline (``scipy.interpolate.make_interp_spline``, k = 3, not-a-knot:
   C^2, exact for cubic motion, so sparse samples of a smooth path keep their derivatives),
   K_pneud by a monotone piecewise cubic (``scipy.interpolate.PchipInterpolator``: a
   resampled value never leaves the range of its two neighbouring samples, so a file of
   stiffness levels and steps gives no K_pneud below the file's).
2. **Smoothing and differentiation in one pass** by a Savitzky-Golay filter (what
   ``scipy.signal.savgol_filter`` with ``deriv`` = 0, 1, 2, 3 and ``mode = "interp"`` computes;
   here on a scaled polynomial basis, :func:`savgol`, since scipy's loses precision beyond a
   few hundred samples at degree 5, and the window is a few thousand at 0.5 Hz): a
   least-squares polynomial of degree :data:`SG_ORDER` = 5 over a sliding window of the
   grid; the value and the derivatives are those of that polynomial at the window's centre,
   and over the first and last half-windows those of the polynomial fitted to the first and
   last window.  Zero phase (no lag), and exact for any polynomial of degree <= 5, at the
   ends as well as inside.

**Bandwidth.**  ``cutoff`` (Hz, ``reference.cutoff``) is the -3 dB frequency of the
position smoothing: the window is the shortest odd number of grid samples whose
Savitzky-Golay response (``scipy.signal.savgol_coeffs``) has fallen to 1/sqrt(2) at or below
``cutoff`` (about (N + 1) / (3.2 M - 4.6) times the Nyquist frequency for degree N and
half-width M, Schafer, IEEE Signal Processing Magazine 28(4), 2011; computed here, not
approximated: :func:`window_for`).  At the default 5 Hz and dt_control = 1 ms: 339 samples
(0.339 s).  Above the corner the response does not vanish: its side lobes stay below
:data:`SG_SIDELOBE_DB` (-16 dB at degree 5); K_pneud is smoothed with the same window.
The derivative estimates are those of the local fit, not the derivatives of the smoothed
position, so their responses differ near the corner: measured on sines (``tests/test_trajectory.py``),
all four gains are 1 within 1e-4 up to a tenth of the cutoff and within 6 % up to half of it;
at the cutoff position, velocity, acceleration and jerk come out at 0.71, 0.82, 0.51 and 0.63.
So the jet is consistent (v_d the derivative of y_d, ...) for what the filter passes: choose
the cutoff at least twice the fastest motion to be followed.  (A jet made consistent by
differentiating the smoothed position instead, e.g. through a spline, would multiply what the
side lobes leak by (2 pi f)^3: noise at 300 Hz would dominate the jerk.)

**Why Savitzky-Golay.**  The alternative, a zero-phase Butterworth (``sosfiltfilt``) followed
by numerical differentiation, has a sharper stop band but (i) pads the ends by reflection,
which bends the second and third derivatives there (a reference that starts moving is read
as one that starts at rest), and (ii) differentiates a filtered signal three times.  The
local polynomial gives the derivatives of one fit and is exact at the ends for polynomial
motion; its noise gain is comparable: white position noise of 0.1 mm RMS at 1 kHz comes out
at a 5 Hz corner as 4.6e-3 m/s^2 and 0.20 m/s^3 RMS (acceleration, jerk), against 5.4e-3 m/s^2
and 0.17 m/s^3 for a 4th-order zero-phase Butterworth at the same -3 dB corner differentiated
through a quintic spline.  Degree 5 (not 3) so that the third derivative is itself fitted
with a quadratic trend in the window rather than read as a constant.

Capacity
--------
Every reference (built-in or from samples) is checked before a run, after the workspace
(``sim.prepare``), against two necessary conditions on the joint reference (y_d, v_d, a_d
of eq. 22) with the controller's parameters (what is known of the rig before a run):

- **speed**, |v_di| <= :func:`valve_capacity` ``.v_max[i]``: the fastest steady piston speed at
  which one valve can fill the growing chamber and the other empty the shrinking one with
  both chambers held at a common pressure P, at the best P:

      v_max,i = max_P  min(q_fill(P), |q_exhaust(P)|) r T_s / (P S_pi),

  q_fill and q_exhaust the valve map's flows at full opening (U = 10 V and 0 V) into and out
  of a chamber at P, r T_s / P the volume of a kilogram of air at P and the supply
  temperature, S_pi the piston area (the larger one: the rod-side chamber needs
  S_ni / S_pi = 84 % of that flow).  0.92 m/s for the synthesized map (at P = 5.2 bar).
- **force** (the acceleration bound), (P_s - P_atm) S_ni >= -f_i and f_i <= (P_s - P_atm) S_pi,
  with f = M(y_d) a_d + C(y_d, v_d) + D(v_d) + G(y_d) the pneumatic force eq. (5) needs to
  move the mass along the reference without an external force (friction eq. 9, gravity):
  the most a cylinder can push (one chamber at supply, the other vented) or pull.  294.6 N
  and 247.2 N (cylinder 1), 294.6 N and 246.0 N (cylinder 2) at P_s = 7 bar.

Both are necessary, not sufficient (the loop also needs room for its stiffness and for
the disturbances); a refusal names the time, the joint, the value and the bound.
"""
from __future__ import annotations

import csv
import functools
import hashlib
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from birthsim_models import params as _params

from . import inputs
from .errors import InfeasibleScenarioError, ScenarioError

SG_ORDER = 5                 # degree of the local polynomial: the third derivative keeps a quadratic trend  [own]
SG_SIDELOBE_DB = -16.0       # dB, the largest side lobe of the degree-5 smoothing response (computed: -16.0 dB
                             # at 41 samples to -16.3 dB at 1001)
CUTOFF_DEFAULT = 5.0         # Hz: the closed-loop mechanics' natural frequency sqrt(K_cl/M)/(2 pi) at the
                             # paper's K_cl = 2000 N/m, M = 2 kg (5.0 Hz): faster content is not followed anyway
CUTOFF_RANGE = (0.01, 100.0)  # Hz: 0.01 Hz is a 100 s window (longer than any bench run); 100 Hz is the
                              # valves' 115 Hz limit frequency (NOTES 2) rounded down
FILE_NYQUIST_FACTOR = 2.0    # the samples' Nyquist rate 1/(2 dt_max) must be this many times the cutoff:
                             # below it, what the smoothing passes is partly the interpolation's  [own]
COVER_TOL = 1e-9             # s: slack on "the samples cover the run" (times read from text)
COLUMNS = {"t": "s", "x_c": "m", "y_c": "m", "K_pneud1": "N/m", "K_pneud2": "N/m"}
REQUIRED_COLUMNS = ("t", "x_c", "y_c")
KPNEU_COLUMNS = ("K_pneud1", "K_pneud2")
U_FILL, U_EXHAUST = 10.0, 0.0   # V: the MPYE set-points of full opening to supply and to exhaust (NOTES 2)
CAPACITY_PRESSURES = 241     # points of the pressure grid on which v_max is maximised (2.5 kPa over 1-7 bar)


class TrajectoryError(ScenarioError):
    """Samples that cannot be a reference (unreadable, not increasing, too sparse, ...); names the value."""


# --------------------------------------------------------------------------- the filter

def sg_basis(window: int, order: int = SG_ORDER) -> np.ndarray:
    """(order + 1, window): the least-squares polynomial coefficients of a window, on x = k / M.

    Row j applied to the window's samples gives the coefficient of x^j of the fitted
    polynomial, x running from -1 to 1 over the window (half-width M).  On the scaled x the
    normal equations stay well conditioned for any window; ``scipy.signal.savgol_coeffs``
    fits on the unscaled k and loses the DC gain beyond a few hundred samples at degree 5
    (its coefficients sum to 3.5e-10 instead of 1 at 1001 samples, scipy 1.17).
    """
    half = (window - 1) // 2
    x = np.arange(-half, half + 1) / half
    A = x[:, None] ** np.arange(order + 1)
    return np.linalg.pinv(A)


def sg_coeffs(window: int, deriv: int, dt: float, order: int = SG_ORDER) -> np.ndarray:
    """The correlation kernel giving the ``deriv``-th derivative at the window's centre (units 1/s^deriv)."""
    half = (window - 1) // 2
    return math.factorial(deriv) * sg_basis(window, order)[deriv] / (half * dt) ** deriv


def _response(coeffs: np.ndarray, f: np.ndarray, fs: float) -> np.ndarray:
    """The (real: symmetric) frequency response of a centred smoothing FIR at frequencies f."""
    k = np.arange(coeffs.size) - (coeffs.size - 1) / 2
    return np.cos(2 * np.pi * np.outer(f, k) / fs) @ coeffs


def _schafer(half: int, fs: float, order: int) -> float:
    """Schafer's estimate of the -3 dB frequency (Hz) for half-width ``half``: (N + 1) / (3.2 M - 4.6) fs / 2."""
    den = 3.2 * half - 4.6
    return min((order + 1) / den * fs / 2, fs / 2) if den > 0 else fs / 2


def corner(window: int, fs: float, order: int = SG_ORDER) -> float:
    """The -3 dB frequency (Hz) of the Savitzky-Golay smoothing of ``window`` samples at rate ``fs``.

    The first frequency where the (real, symmetric) response falls to 1/sqrt(2): bracketed on a
    grid up to three times Schafer's estimate, then solved (``scipy.optimize.brentq``).
    """
    from scipy.optimize import brentq
    c = sg_coeffs(window, 0, 1.0, order)
    g = lambda f: _response(c, np.atleast_1d(f), fs) - 1 / math.sqrt(2)     # noqa: E731
    f = np.linspace(0.0, min(3 * _schafer((window - 1) // 2, fs, order), fs / 2), 257)
    below = np.flatnonzero(g(f) < 0)
    if below.size == 0:
        return fs / 2
    i = int(below[0])
    return float(brentq(lambda x: float(g(x)[0]), f[i - 1], f[i]))


@functools.lru_cache(maxsize=64)
def window_for(cutoff: float, dt: float, order: int = SG_ORDER) -> int:
    """The shortest odd window (samples at step ``dt``) whose smoothing is down 3 dB at or below ``cutoff`` Hz."""
    fs = 1.0 / dt
    smallest = order // 2 + 1
    half = max(int(round(((order + 1) * fs / (2 * cutoff) + 4.6) / 3.2)), smallest)    # Schafer's estimate
    for _ in range(4):                       # the corner scales as 1/M: jump, then step
        nxt = max(int(round(half * corner(2 * half + 1, fs, order) / cutoff)), smallest)
        if abs(nxt - half) <= 1:
            break
        half = nxt
    while half > smallest and corner(2 * (half - 1) + 1, fs, order) <= cutoff:
        half -= 1
    while corner(2 * half + 1, fs, order) > cutoff:
        half += 1
    return 2 * half + 1


def savgol(y: np.ndarray, window: int, deriv: int, dt: float, order: int = SG_ORDER) -> np.ndarray:
    """``scipy.signal.savgol_filter(y, window, order, deriv, delta=dt, mode="interp")`` on the scaled basis.

    Inside: the correlation with :func:`sg_coeffs` (``scipy.signal.fftconvolve``, so that long
    windows cost n log n); over the first and last half-windows: the derivative of the
    polynomial fitted to the first and last window, as ``mode="interp"`` does.
    """
    from numpy.polynomial import polynomial as npoly
    from scipy.signal import fftconvolve
    y = np.asarray(y, float)
    half = (window - 1) // 2
    out = np.empty_like(y)
    out[half:y.size - half] = fftconvolve(y, sg_coeffs(window, deriv, dt, order)[::-1], mode="valid")
    basis = sg_basis(window, order)
    x_edge = np.arange(-half, 0) / half               # the first half-window, on the scaled x
    scale = 1.0 / (half * dt) ** deriv
    for sl, seg, x in ((slice(0, half), y[:window], x_edge), (slice(y.size - half, None), y[-window:], -x_edge[::-1])):
        out[sl] = scale * npoly.polyval(x, npoly.polyder(basis @ seg, deriv))
    return out


def smooth(y: np.ndarray, dt: float, cutoff: float, derivs: int) -> np.ndarray:
    """(n, derivs + 1): y on a uniform grid of step dt smoothed (-3 dB at cutoff) and its derivatives."""
    w = window_for(cutoff, dt)
    return np.stack([savgol(y, w, d, dt) for d in range(derivs + 1)], axis=1)


# --------------------------------------------------------------------------- samples

@dataclass(frozen=True, eq=False)
class FileReference:
    """Reference samples (t, x_c, y_c, optionally K_pneud1, K_pneud2), checked; see the module's doc.

    Build with :meth:`read` (a CSV or NPZ file) or :meth:`from_arrays`; :meth:`jet` and
    :meth:`kpneu` give what the controllers need on a control grid; :meth:`attach` makes a
    scenario follow it.
    """

    t: np.ndarray
    x_c: np.ndarray
    y_c: np.ndarray
    K_pneud: np.ndarray | None      # (n, 2) or None
    source: str                     # where the samples came from (a path or "<arrays>")
    sha256: str                     # of the samples (the file's bytes, or the arrays' float64 bytes)

    @classmethod
    def from_arrays(cls, t, x_c, y_c, K_pneud1=None, K_pneud2=None, source: str = "<arrays>") -> FileReference:
        """Samples from Python arrays (1-D, one value per time; K_pneud1 and K_pneud2 both or neither)."""
        cols = {"t": t, "x_c": x_c, "y_c": y_c}
        if (K_pneud1 is None) != (K_pneud2 is None):
            raise TrajectoryError(f"{source}: K_pneud1 and K_pneud2 go together (got only "
                                  f"{'K_pneud1' if K_pneud2 is None else 'K_pneud2'})")
        if K_pneud1 is not None:
            cols.update(K_pneud1=K_pneud1, K_pneud2=K_pneud2)
        arrays = {k: _column(source, k, v) for k, v in cols.items()}
        digest = hashlib.sha256(b"".join(arrays[k].tobytes() for k in arrays)).hexdigest()
        return cls._checked(arrays, source, digest)

    @classmethod
    def read(cls, path: str | Path) -> FileReference:
        """Samples from a CSV (header row of column names) or an NPZ file (arrays by name)."""
        path = Path(path)
        data = inputs.read_bytes(path, inputs.TRAJECTORY_MAX, TrajectoryError)     # a regular file, capped
        digest = hashlib.sha256(data).hexdigest()
        if path.suffix.lower() == ".npz":
            arrays = _read_npz(path, data)
        elif path.suffix.lower() in (".csv", ".txt"):
            arrays = _read_csv(path, data)
        else:
            raise TrajectoryError(f"reference file {path}: expected a .csv or .npz file")
        return cls._checked(arrays, str(path), digest)

    @classmethod
    def _checked(cls, arrays: dict, source: str, digest: str) -> FileReference:
        unknown = sorted(set(arrays) - set(COLUMNS))
        if unknown:
            raise TrajectoryError(f"{source}: unknown column(s) {', '.join(unknown)}; known: {', '.join(COLUMNS)}")
        missing = [c for c in REQUIRED_COLUMNS if c not in arrays]
        if missing:
            raise TrajectoryError(f"{source}: missing column(s) {', '.join(missing)} (needs t, x_c, y_c)")
        has_k = [c for c in KPNEU_COLUMNS if c in arrays]
        if len(has_k) == 1:
            raise TrajectoryError(f"{source}: K_pneud1 and K_pneud2 go together (got only {has_k[0]})")
        n = {k: v.size for k, v in arrays.items()}
        if len(set(n.values())) != 1:
            raise TrajectoryError(f"{source}: the columns have different lengths: "
                                  + ", ".join(f"{k} {v}" for k, v in n.items()))
        t = arrays["t"]
        if t.size < 2:
            raise TrajectoryError(f"{source}: {t.size} sample(s); at least 2 are needed")
        dt = np.diff(t)
        if not np.all(dt > 0):
            i = int(np.flatnonzero(~(dt > 0))[0])
            raise TrajectoryError(f"{source}: t must be strictly increasing: sample {i + 1} has "
                                  f"t = {float(t[i + 1])!r} s after t = {float(t[i])!r} s")
        from .scenario import K_PNEUD, POSITION
        for c in ("x_c", "y_c"):
            _in_bounds(source, c, arrays[c], POSITION[0], POSITION[1], "m")
        K = None
        if has_k:
            for c in KPNEU_COLUMNS:
                _in_bounds(source, c, arrays[c], K_PNEUD.lo, K_PNEUD.hi, "N/m", lo_open=True)
            K = np.stack([arrays["K_pneud1"], arrays["K_pneud2"]], axis=1)
        return cls(t, arrays["x_c"], arrays["y_c"], K, source, digest)

    # ----------------------------------------------------------------------- on a grid

    def _grid_checks(self, t_grid: np.ndarray, cutoff: float) -> float:
        """The grid's step, after checking that the samples cover it and are dense enough for ``cutoff``."""
        lo, hi = CUTOFF_RANGE
        if not (lo <= cutoff <= hi):
            raise TrajectoryError(f"{self.source}: cutoff = {cutoff:g} Hz is outside [{lo:g}, {hi:g}] Hz")
        if t_grid.size < 2:
            raise TrajectoryError(f"{self.source}: a control grid of {t_grid.size} instant(s) is too short")
        dt = float(t_grid[1] - t_grid[0])
        if not np.allclose(np.diff(t_grid), dt, rtol=1e-9, atol=1e-12):
            raise TrajectoryError(f"{self.source}: the control grid is not uniform")
        if self.t[0] > t_grid[0] + COVER_TOL or self.t[-1] < t_grid[-1] - COVER_TOL:
            raise TrajectoryError(f"{self.source}: the samples cover t = {self.t[0]:g} to {self.t[-1]:g} s; the run "
                                  f"needs {t_grid[0]:g} to {t_grid[-1]:g} s (shorten scenario.duration, or extend "
                                  f"the samples)")
        gap = float(np.max(np.diff(self.t)))
        gap_max = 1.0 / (2 * FILE_NYQUIST_FACTOR * cutoff)
        if gap > gap_max * (1 + 1e-9):
            i = int(np.argmax(np.diff(self.t)))
            raise TrajectoryError(f"{self.source}: samples {gap:g} s apart at t = {self.t[i]:g} s; at cutoff = "
                                  f"{cutoff:g} Hz they may be at most 1/({2 * FILE_NYQUIST_FACTOR:g} cutoff) = "
                                  f"{gap_max:g} s apart (lower reference.cutoff, or sample more densely)")
        w = window_for(cutoff, dt)
        if w > t_grid.size:
            raise TrajectoryError(f"{self.source}: at cutoff = {cutoff:g} Hz the smoothing window is {w} control "
                                  f"periods ({w * dt:g} s), longer than the run ({t_grid.size} periods); raise "
                                  f"reference.cutoff or scenario.duration")
        return dt

    def _resample(self, y: np.ndarray, t_grid: np.ndarray, monotone: bool) -> np.ndarray:
        """y at the grid instants: a cubic spline (positions), or a monotone cubic (``monotone``: K_pneud)."""
        from scipy.interpolate import PchipInterpolator, make_interp_spline
        if monotone or self.t.size < 4:
            return PchipInterpolator(self.t, y, extrapolate=True)(t_grid)
        return make_interp_spline(self.t, y, k=3)(t_grid)

    def jet(self, t_grid, cutoff: float = CUTOFF_DEFAULT) -> np.ndarray:
        """(n, 2, 4): x_cd, y_cd and their first three derivatives on the uniform grid ``t_grid``."""
        t_grid = np.asarray(t_grid, float)
        dt = self._grid_checks(t_grid, cutoff)
        out = np.zeros((t_grid.size, 2, 4))
        for i, y in enumerate((self.x_c, self.y_c)):
            out[:, i, :] = smooth(self._resample(y, t_grid, False), dt, cutoff, 3)
        return out

    def kpneu(self, t_grid, cutoff: float = CUTOFF_DEFAULT):
        """(K_pneud, dK_pneud), each (n, 2), on the grid; None if the samples have no K_pneud."""
        if self.K_pneud is None:
            return None
        t_grid = np.asarray(t_grid, float)
        dt = self._grid_checks(t_grid, cutoff)
        K, dK = np.zeros((t_grid.size, 2)), np.zeros((t_grid.size, 2))
        for j in range(2):
            s = smooth(self._resample(self.K_pneud[:, j], t_grid, True), dt, cutoff, 1)
            K[:, j], dK[:, j] = s[:, 0], s[:, 1]
        if not np.all(K > 0):
            k = int(np.flatnonzero(~(K > 0).all(axis=1))[0])
            raise TrajectoryError(f"{self.source}: the smoothed K_pneud is {K[k].min():g} N/m at t = {t_grid[k]:g} s: "
                                  f"must stay positive (a step down to near 0 rings below it; lower reference.cutoff "
                                  f"or raise the level)")
        return K, dK

    # ----------------------------------------------------------------------- files

    def save(self, path: str | Path) -> Path:
        """Write the samples as an NPZ file (``reference.path`` of a scenario, a sweep's reference)."""
        path = Path(path)
        cols = {"t": self.t, "x_c": self.x_c, "y_c": self.y_c}
        if self.K_pneud is not None:
            cols.update(K_pneud1=self.K_pneud[:, 0], K_pneud2=self.K_pneud[:, 1])
        with open(path, "wb") as f:
            np.savez(f, **cols)
        return path

    def attach(self, sc, cutoff: float | None = None, kpneu: str = "auto"):
        """``sc`` (a Scenario) following these samples: ``reference.type = "file"`` with them in memory.

        ``kpneu`` is ``reference.kpneu``: with K_pneud samples and ``"auto"`` or ``"file"`` the
        scenario's ``[kpneu]`` table is dropped (the samples' K_pneud is used).  The scenario's
        tables record ``reference.path`` = the samples' source and ``reference.sha256`` their
        hash; to run it in a sweep (whose workers read files), :meth:`save` the samples and name
        the file.
        """
        from . import scenario as scenario_mod, settings
        tables = dict(sc.tables) if sc.tables is not None else settings.as_dict(sc)
        tables.pop("reference", None)
        if self.K_pneud is not None and kpneu != "table":
            tables.pop("kpneu", None)           # K_pneud from the samples: one source for one signal
        ref = {"type": "file", "path": self.source, "kpneu": kpneu, "sha256": self.sha256}
        if cutoff is not None:
            ref["cutoff"] = cutoff
        tables["reference"] = ref
        new = scenario_mod.validate(tables, sc.source)
        return scenario_mod.with_samples(new, self)


def _column(source: str, name: str, v) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise TrajectoryError(f"{source}: column {name} is not numeric") from None
    if a.ndim != 1:
        raise TrajectoryError(f"{source}: column {name} has shape {a.shape}; expected one value per sample (1-D)")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise TrajectoryError(f"{source}: column {name}, sample {int(bad[0])}: {float(a[bad[0]])!r} is not finite")
    return np.ascontiguousarray(a)


def _in_bounds(source, name, a, lo, hi, unit, lo_open=False):
    bad = np.flatnonzero(~(((a > lo) if lo_open else (a >= lo)) & (a <= hi)))
    if bad.size:
        i = int(bad[0])
        left = "(" if lo_open else "["
        raise TrajectoryError(f"{source}: column {name}, sample {i}: {a[i]:g} {unit} is outside {left}{lo:g}, "
                              f"{hi:g}] {unit}")


def _read_csv(path: Path, data: bytes) -> dict:
    text = inputs.decode_text(data, path, inputs.TRAJECTORY_MAX.what, TrajectoryError)
    lines = [ln.split("#", 1)[0] for ln in text.splitlines()]
    rows = [r for r in csv.reader(io.StringIO("\n".join(lines))) if any(c.strip() for c in r)]
    if not rows:
        raise TrajectoryError(f"reference file {path}: empty (expected a header row t, x_c, y_c[, K_pneud1, K_pneud2])")
    head = [c.strip() for c in rows[0]]
    if len(set(head)) != len(head):
        raise TrajectoryError(f"reference file {path}: repeated column name in the header {head}")
    cols = {h: [] for h in head}
    for r_i, row in enumerate(rows[1:], start=2):
        if len(row) != len(head):
            raise TrajectoryError(f"reference file {path}: data row {r_i} has {len(row)} fields; the header has "
                                  f"{len(head)}")
        for h, cell in zip(head, row, strict=True):
            try:
                cols[h].append(float(cell))
            except ValueError:
                raise TrajectoryError(f"reference file {path}: data row {r_i}, column {h}: {cell.strip()!r} is not "
                                      f"a number") from None
    return {h: _column(str(path), h, v) for h, v in cols.items()}


def _read_npz(path: Path, data: bytes) -> dict:
    arrays = inputs.npz_bytes_arrays(data, path, inputs.TRAJECTORY_MAX, TrajectoryError)   # decompressed, capped
    return {k: _column(str(path), k, v) for k, v in arrays.items()}


_CACHE: dict = {}


def read_cached(path: Path) -> FileReference:
    """:meth:`FileReference.read`, remembered by (path, size, modification time) for a sweep's many variants."""
    try:
        st = Path(path).stat()
    except OSError as exc:
        raise TrajectoryError(f"reference file {path}: cannot read it: {exc.strerror or exc}") from None
    key = (str(Path(path).resolve()), st.st_size, st.st_mtime_ns)
    if key not in _CACHE:
        if len(_CACHE) > 16:
            _CACHE.clear()
        _CACHE[key] = FileReference.read(path)
    return _CACHE[key]


# --------------------------------------------------------------------------- capacity

@dataclass(frozen=True)
class Capacity:
    """The bounds of the module's doc, per cylinder (1, 2): m/s and N."""

    v_max: np.ndarray        # fastest steady piston speed the valves can feed (m/s)
    P_best: float            # the common chamber pressure where it is reached (Pa)
    f_push: np.ndarray       # (P_s - P_atm) S_pi: the largest extending force (N)
    f_pull: np.ndarray       # (P_s - P_atm) S_ni: the largest retracting force (N), a magnitude
    P_s: float               # the supply pressure: the valve map's highest pressure (Pa)


def _map_pressures(lib, valve_map=None) -> tuple[float, float]:
    """The valve map's pressure range (Pa): its top is the supply pressure it was made for.

    From ``valve_map`` (a run-time map: an object with ``table.P``, issue 12 item 2) when given,
    else from the library's manifest (a map compiled into the library), else the default map.
    """
    if valve_map is not None:
        P = np.asarray(valve_map.table.P, float)
        return float(P.min()), float(P.max())
    rng = lib.manifest.get("valve_map", {}).get("pressure_range")
    if rng is None:
        from . import valve_maps                 # maps as run-time data
        return _map_pressures(lib, valve_maps.default())
    return float(rng[0]), float(rng[1])


def valve_capacity(lib, p, valve_map=None) -> Capacity:
    """The speed and force capacity of both cylinders (module doc), from the valve map of ``lib``
    (or ``valve_map``, a run-time map passed to ``valve_flow`` as its ``valve_map`` input)."""
    p = np.asarray(p, float)
    P = lambda n: float(p[_params.INDEX[n]])        # noqa: E731
    lo, P_s = _map_pressures(lib, valve_map)
    P_grid = np.linspace(max(lo, P("P_atm")), P_s, CAPACITY_PRESSURES)[1:-1]   # the ends cannot fill or vent
    n = P_grid.size
    press = np.repeat(P_grid[:, None], 4, axis=1)
    kw = {} if valve_map is None else {"valve_map": valve_map.vector}
    fill = lib.valve_flow.batch(U=np.full((n, 4), U_FILL), P=press, p=p, **kw)
    vent = lib.valve_flow.batch(U=np.full((n, 4), U_EXHAUST), P=press, p=p, **kw)
    flow = np.minimum(fill, -vent)                  # kg/s per chamber (p1, n1, p2, n2)
    vol = P("r") * P("T_s") / P_grid                # m^3 per kg at P and the supply temperature
    v_max, P_best = np.zeros(2), 0.0
    for i, (ch, area) in enumerate(((0, "S_p1"), (2, "S_p2"))):
        v = np.minimum(flow[:, ch], flow[:, ch + 1]) * vol / P(area)
        k = int(np.argmax(v))
        v_max[i] = max(float(v[k]), 0.0)
        P_best = float(P_grid[k]) if i == 0 else P_best
    dP = P_s - P("P_atm")
    return Capacity(v_max, P_best, dP * np.array([P("S_p1"), P("S_p2")]), dP * np.array([P("S_n1"), P("S_n2")]), P_s)


def check_capacity(lib, sc, t: np.ndarray, jr, p, valve_map=None) -> None:
    """Refuse a joint reference (``joint_reference`` outputs q_d, v_d, a_d) beyond :func:`valve_capacity`
    (with the controller's parameters ``p`` and, when maps are run-time data, the controller's map)."""
    cap = valve_capacity(lib, p, valve_map)
    v = np.asarray(jr.v_d, float)
    over = np.abs(v) > cap.v_max
    if over.any():
        k, i = (int(a[0]) for a in np.nonzero(over))
        raise InfeasibleScenarioError(
            f"{sc.source}: the reference is faster than the valves can feed at t = {t[k]:.3f} s: |v_d{i + 1}| = "
            f"{abs(v[k, i]):.4g} m/s > {cap.v_max[i]:.4g} m/s (valve capacity of cylinder {i + 1}: full flow in and "
            f"out at the best common chamber pressure, {cap.P_best / 1e5:.2f} bar; birthsim.trajectory)")
    q, a = np.asarray(jr.q_d, float), np.asarray(jr.a_d, float)
    Mq = lib.mass_matrix.batch(q=q, p=p)
    f = (np.einsum("nij,nj->ni", Mq, a) + lib.coriolis.batch(q=q, qdot=v, p=p) + lib.friction.batch(qdot=v, p=p)
         + lib.gravity.batch(q=q, p=p))
    over = (f > cap.f_push) | (-f > cap.f_pull)
    if over.any():
        k, i = (int(x[0]) for x in np.nonzero(over))
        lim = cap.f_push[i] if f[k, i] > 0 else -cap.f_pull[i]
        raise InfeasibleScenarioError(
            f"{sc.source}: the reference needs more force than cylinder {i + 1} has at t = {t[k]:.3f} s: "
            f"f_{i + 1} = {f[k, i]:.4g} N (eq. 5 along the reference: a_d{i + 1} = {a[k, i]:.4g} m/s^2, friction, "
            f"gravity) beyond {lim:.4g} N = {'+' if lim > 0 else '-'}(P_s - P_atm) "
            f"S_{'p' if lim > 0 else 'n'}{i + 1} at P_s = {cap.P_s / 1e5:g} bar (birthsim.trajectory)")


def describe_capacity(lib, p, valve_map=None) -> str:
    """One line per cylinder: the capacity bounds (for reports and the docs)."""
    cap = valve_capacity(lib, p, valve_map)
    return "\n".join(f"cylinder {i + 1}: |v| <= {cap.v_max[i]:.3f} m/s, -{cap.f_pull[i]:.1f} N <= f <= "
                     f"{cap.f_push[i]:.1f} N" for i in range(2))

