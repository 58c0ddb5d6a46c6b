"""The time signals of a scenario, sampled at the control instants t_k = k dt_control.

The built-in references are analytic (with their derivatives in closed form), so the
joint references of section 5 (C^3 positions, C^1 stiffnesses) are exact; a reference
from samples (``reference.type = "file"``) is smoothed and differentiated on the control
grid as :mod:`birthsim.trajectory` says (:class:`FileReference`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from birthsim_models import layout as L

from .errors import ScenarioError
from .scenario import Scenario
from .trajectory import FileReference, TrajectoryError, read_cached

__all__ = ["FileReference", "Plateau", "cartesian_jet", "force", "kpneu_reference", "reference_samples", "schedule"]


@dataclass
class Plateau:
    """One disturbance plateau: the window measured with eq. (B.1) and its settings."""
    index: int
    direction: str          # "x", "y" or "xy"
    t_on: float             # the plateau's force is fully applied from here (s)
    t_start: float          # measurement window (s)
    t_end: float
    F_x: float
    F_y: float
    K_set_x: float
    K_set_y: float
    B_cl1: float
    B_cl2: float
    K_set_xy: float = 0.0   # off-diagonal of K_cart (N/m)
    rest_x: tuple = ()      # (t0, t1): before F_ex ramps up in this period (s), if x is loaded
    rest_y: tuple = ()      # likewise before F_ey


def reference_samples(sc: Scenario) -> FileReference:
    """The samples of a ``reference.type = "file"`` scenario: those given in Python, else the file's (checked)."""
    r = sc.reference
    if sc.samples is not None:
        return sc.samples
    path = r.resolve(sc.source)
    ref = read_cached(path)
    if r.sha256 and ref.sha256 != r.sha256:
        raise TrajectoryError(f"{sc.source}: reference.path = {r.path!r}: the file's SHA-256 is {ref.sha256}, not "
                              f"reference.sha256 = {r.sha256} (the file changed)")
    return ref


def cartesian_jet(sc: Scenario, t: np.ndarray) -> np.ndarray:
    """(n, 2, 4): position, velocity, acceleration, jerk of (x_cd, y_cd)."""
    r = sc.reference
    jet = np.zeros((t.size, 2, 4))
    if r.type == "file":
        jet = reference_samples(sc).jet(t, r.cutoff)
    elif r.type == "constant":
        jet[:, 0, 0], jet[:, 1, 0] = r.x, r.y
    elif r.type == "tracking":
        # Section 7.1: x_cd = x0 + vx t, y_cd = y0 + amp sin(wx x_cd)
        x = r.x0 + r.vx * t
        w = r.wx * r.vx                                         # rad/s
        ph = r.wx * x
        jet[:, 0, 0], jet[:, 0, 1] = x, r.vx
        jet[:, 1, 0] = r.y0 + r.amp * np.sin(ph)
        jet[:, 1, 1] = r.amp * w * np.cos(ph)
        jet[:, 1, 2] = -r.amp * w**2 * np.sin(ph)
        jet[:, 1, 3] = -r.amp * w**3 * np.cos(ph)
    elif r.type == "circle":
        # Section 8.1: x_cd = xc + R cos(omega t), y_cd = yc + R sin(omega t)
        R, w = r.radius, r.omega
        c, s = np.cos(w * t), np.sin(w * t)
        jet[:, 0, :] = np.stack([r.xc + R * c, -R * w * s, -R * w**2 * c, R * w**3 * s], axis=1)
        jet[:, 1, :] = np.stack([r.yc + R * s, R * w * c, -R * w**2 * s, -R * w**3 * c], axis=1)
    return jet


def kpneu_reference(sc: Scenario, t: np.ndarray):
    """(K_pneud, dK_pneud), each (n, 2) in the order (cylinder 1, cylinder 2).

    From the ``[kpneu]`` table, or from a file reference's K_pneud columns (``reference.kpneu``).
    """
    r = sc.reference
    if r.type == "file" and r.kpneu != "table":
        got = reference_samples(sc).kpneu(t, r.cutoff)
        if got is None and r.kpneu == "file":
            raise ScenarioError(f"{sc.source}: reference.kpneu = 'file', but {r.path} has no K_pneud1, K_pneud2 "
                                f"columns")
        if got is not None:
            if "kpneu" in (sc.tables or {}):
                raise ScenarioError(f"{sc.source}: {r.path} gives K_pneud1, K_pneud2 (reference.kpneu = "
                                    f"{r.kpneu!r}), and a [kpneu] table gives them too: remove [kpneu], or set "
                                    f"reference.kpneu = 'table' to use it")
            return got
    k = sc.kpneu
    K = np.zeros((t.size, 2))
    dK = np.zeros((t.size, 2))
    if k.type == "constant":
        K[:, 0], K[:, 1] = k.K1, k.K2
        return K, dK
    # Section 7.1: a succession of random steps smoothed by tanh (C^1): seeded.  hold, tau > 0
    # and low < high are the schema's (scenario.RandomStepsKpneu).
    rng = np.random.default_rng(sc.seed)
    times = np.arange(k.t_first, sc.duration, k.hold)
    for j, (K0, rng_ab) in enumerate(((k.K1_0, k.K1_range), (k.K2_0, k.K2_range))):
        levels = np.concatenate([[K0], rng.uniform(rng_ab[0], rng_ab[1], times.size)])
        K[:, j] = K0
        for tk, dlev in zip(times, np.diff(levels), strict=True):
            a = np.tanh((t - tk) / k.tau)
            K[:, j] += dlev * (1 + a) / 2
            dK[:, j] += dlev * (1 - a**2) / (2 * k.tau)
    return K, dK


def schedule(sc: Scenario, t: np.ndarray) -> np.ndarray:
    """(n, layout sched): K_clx, K_cly, B_cl1, B_cl2, K_clxy at each control instant."""
    s = sc.schedule
    ones = np.ones(t.size)
    if s.type == "constant":
        return L.SCHED.pack({n: getattr(s, n) * ones for n in L.SCHED.names})
    # one entry per period (equal lengths: scenario.PeriodSchedule); the last one holds
    idx = np.minimum((t // s.period).astype(int), len(s.K_cl) - 1)
    K = np.asarray(s.K_cl, float)[idx]
    K_xy = np.asarray(s.K_clxy, float)[idx] if s.K_clxy else 0.0 * ones
    return L.SCHED.pack({"K_clx": K, "K_cly": K, "B_cl1": np.asarray(s.B_cl1, float)[idx],
                         "B_cl2": np.asarray(s.B_cl2, float)[idx], "K_clxy": K_xy})


def _hand(sc: Scenario, t: np.ndarray):
    """Section 8.2's pushes by hand (scenario.HandForce): an x push, then a y push, noisy, with a cross component."""
    f = sc.force
    F = np.zeros((t.size, 2))
    rng = np.random.default_rng([sc.seed, 82])           # apart from the other seeded signals (8.2)
    dt = float(t[1] - t[0]) if t.size > 1 else sc.dt_control
    a = math.exp(-2 * math.pi * f.noise_hz * dt)         # first-order low-pass, unit-RMS output
    plateaus = []
    sched = schedule(sc, t)
    for k, (axis, level, t_on) in enumerate((("x", f.F_x, f.x_on), ("y", f.F_y, f.y_on))):
        env = _ramp(t, t_on, t_on + f.ramp + f.hold, f.ramp)
        from scipy.signal import lfilter      # here, not at import: scipy.signal costs every process 1-2 s
        n = lfilter([math.sqrt(1 - a * a)], [1.0, -a], rng.standard_normal(t.size))
        push = level * env * (1 + f.noise * n)
        i_main = 0 if axis == "x" else 1
        F[:, i_main] += push
        F[:, 1 - i_main] += f.cross * push
        t_end = t_on + f.ramp + f.hold
        if t_end > sc.duration + 1e-12:
            continue
        i = min(int(np.searchsorted(t, t_end - f.measure)), t.size - 1)
        rest = (t_on - f.rest, t_on)
        plateaus.append(Plateau(k, axis, t_on + f.ramp, t_end - f.measure, t_end,
                                level if axis == "x" else 0.0, level if axis == "y" else 0.0,
                                *(sched[i, L.SCHED[n_]] for n_ in ("K_clx", "K_cly", "B_cl1", "B_cl2", "K_clxy")),
                                rest_x=rest if axis == "x" else (), rest_y=rest if axis == "y" else ()))
    return F, plateaus


def _ramp(t, t_on, t_off, ramp):
    """0 -> 1 -> 0 with raised-cosine ramps of length ramp starting at t_on and t_off."""
    def up(tt):
        u = np.clip(tt / ramp, 0, 1)
        return 0.5 - 0.5 * np.cos(np.pi * u)
    return up(t - t_on) - up(t - t_off)


def force(sc: Scenario, t: np.ndarray):
    """(F_cart (n, 2), plateaus) of the scenario."""
    f = sc.force
    F = np.zeros((t.size, 2))
    plateaus: list[Plateau] = []
    if f.type == "none":
        return F, plateaus
    if f.type == "hand":
        return _hand(sc, t)
    # Section 7.2 read as in NOTES 5: per period a y-only, a both and an x-only plateau
    # (F_ex and F_ey shifted by a quarter of their cycle).  The order of the switching times
    # and the fit of the measurement window are the schema's (scenario.PlateauForce).
    P = f.period
    tau = np.mod(t, P)
    period_idx = (t // P).astype(int)
    active = period_idx < f.n_periods
    F[:, 0] = f.F_x * _ramp(tau, f.x_on, f.x_off, f.ramp) * active
    F[:, 1] = f.F_y * _ramp(tau, f.y_on, f.y_off, f.ramp) * active
    sched = schedule(sc, t)
    k = 0
    for j in range(f.n_periods):
        t0 = j * P
        for direction, on, end in (("y", f.y_on, f.x_on), ("xy", f.x_on, f.y_off), ("x", f.y_off, f.x_off)):
            t_end = t0 + end
            t_start = t_end - f.measure
            if t_end > sc.duration + 1e-12:
                break
            i = min(int(np.searchsorted(t, t_start)), t.size - 1)
            rest = {ax: (max(t0 + ax_on - f.rest, prev), t0 + ax_on) if ax in direction else ()
                    for ax, ax_on, prev in (("x", f.x_on, t0 + f.y_on + f.ramp),
                                            ("y", f.y_on, max(0.0, t0 - f.period + f.x_off + f.ramp)))}
            plateaus.append(Plateau(k, direction, t0 + on + f.ramp, t_start, t_end,
                                    f.F_x if "x" in direction else 0.0, f.F_y if "y" in direction else 0.0,
                                    *(sched[i, L.SCHED[n]] for n in ("K_clx", "K_cly", "B_cl1", "B_cl2", "K_clxy")),
                                    rest_x=rest["x"], rest_y=rest["y"]))
            k += 1
    return F, plateaus
