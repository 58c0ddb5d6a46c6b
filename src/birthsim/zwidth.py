"""``python -m birthsim.zwidth``: the rendered impedance in frequency, its passivity (Z-width) and its validation.

At a pose (a scenario's reference and schedule, default section 7.2's ``disturbance`` at t = 0:
K_clx = K_cly = 1500 N/m, B_cl = 250 / 500 N s/m, unloaded) each controller's closed loop is
linearized over one control period (:mod:`birthsim.linearize`), and from it

- the rendered impedance Z(e^{jwT}) = F / X (N/m) per axis (Z_ii = 1 / H_ii, H = X / F the 2x2
  compliance: the impedance of a push along one axis with the other free) and the 2x2 matrix
  H^-1, against the request M s^2 + B s + K at s = jw (M = J^-T M(q) J^-1, the plant's own
  apparent mass at the end effector: no controller shapes it; B = J^-T diag(B_cl) J^-1; K =
  K_cart), plotted in ``impedance_<controller>.png``;
- passivity at the port the simulator implements, a force held over each period T (the work of
  the hand over period k is F_k . (x_k+1 - x_k)): the port impedance Z_p = F / ((x_k+1 - x_k) / T)
  = T H^-1 / (z - 1), z = e^{jwT}, must have a positive semidefinite Hermitian part
  (Re Z_p >= 0 per axis) at every frequency up to Nyquist (1 / 2T).  This is Colgate's
  criterion on the force / velocity impedance, the one whose real part is a damping (for
  M s^2 + B s + K it is B); Re(F / X) = K - M w^2 is not a passivity measure.  Over a grid of
  K (K_clx = K_cly) and B (B_cl1, with B_cl2 / B_cl1 of the pose's schedule) this is the Z-width
  map, one per controller: each point passive, not passive (the smallest eigenvalue of the
  Hermitian part, N s/m, and where), unstable (a pole outside the unit circle), or infeasible
  (refused by the controller's tuning checks, :func:`birthsim.feasibility.check`: eq. (64) for
  the paper's designs; marked, not computed);
- ``--validate``: the linearization against the compiled simulator driven by a small chirp force.

Validation method.  From the equilibrium, one run per axis: a logarithmic chirp force F_a(t) of
CHIRP_F0 to CHIRP_F1 Hz (Tukey taper), held per period as the simulator holds every force, then
zero force until the response has decayed (the tail: the slowest pole's decay to DECAY of its
start); the estimate is the ratio of the discrete Fourier transforms of the end-effector position
and of the force, H(f_k) = X(f_k) / F(f_k) at every bin.  For a discrete-time linear system
starting and ending at rest this ratio is exact (no leakage: the record holds the whole
response; no noise in the ideal loop); what remains is the loop's nonlinearity.  The method's
own error is measured, not assumed: the same estimate of the linear model's own response
(``method_error``, printed).  The chirp's amplitude is set so that the linear model's peak piston
speed is CHIRP_SPEED_FRACTION of the friction's v_sgn: well inside the smoothed Coulomb law's
linear range (tanh(u) = u (1 - u^2 / 3 ...): 0.3 % at u = 0.1) and far above the valve chain's
fine structure at zero flow (:mod:`birthsim.linearize`).  Compared on the bins from VALIDATE_F_LO
to VALIDATE_F_HI (20 Hz, the issue's target): |Z_sim / Z_lin| - 1 and arg(Z_sim / Z_lin).

    python -m birthsim.zwidth                                   # the three controllers at 7.2: figure, JSON
    python -m birthsim.zwidth --validate                        # chirp vs linearization, worst distances
    python -m birthsim.zwidth --controller impedance --K 500:4000:8 --B 100:1000:7
    python -m birthsim.zwidth --validate --load=-50,50           # about the loaded equilibrium of 7.2

Needs the compiled library (``make codegen``) and CasADi (the symbolic extra of ``make setup``).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from birthsim_models import controller_table
from birthsim_models import layout as L
from birthsim_models import params as _params

# chirp validation (own choices, justified in the module docstring)
CHIRP_F0, CHIRP_F1 = 0.1, 40.0      # Hz, the sweep: a factor 2 beyond the compared band at each end
CHIRP_S = 20.0                      # s, sweep duration (4 octaves per ~2.3 s)
CHIRP_TAPER = 0.05                  # Tukey taper fraction
CHIRP_SPEED_FRACTION = 0.1          # peak piston speed of the linear response / v_sgn
SPEED_FRACTION_MAX = 1.0            # beyond v_sgn the smoothed Coulomb law is no longer near its slope
DECAY = 1e-9                        # the tail lasts until the slowest pole has decayed to this
TAIL_MAX_S = 60.0                   # s, longest tail (a slower loop is refused: no exact estimate)
SINE_CYCLES = 40                    # cycles of the sinusoidal push of sine_work (the second half is measured)
VALIDATE_F_LO, VALIDATE_F_HI = 0.2, 20.0   # Hz, the compared band (the target: up to 20 Hz)
TOL_MAG, TOL_PHASE_DEG = 0.05, 5.0  # the target
# frequency grids
BODE_F = (0.05, None, 400)          # Hz: from, to (None: Nyquist), points (log)
PASSIVE_RTOL = 1e-9                 # an eigenvalue of He(Z_p) above -this |Z_p| counts as >= 0 (rounding)
# default Z-width grid (N/m, N s/m), around the paper's 1500-3000 N/m and 250-500 N s/m
K_GRID = (250.0, 6000.0, 8)
B_GRID = (25.0, 1500.0, 7)
GRID_MAX = 40                        # points per axis of the grid (each is one linearization)
OUT = Path("runs/zwidth")


def nyquist(dt: float) -> float:
    return 0.5 / dt


def frequencies(dt: float, lo: float = BODE_F[0], hi: float | None = None, n: int = BODE_F[2]) -> np.ndarray:
    """A log grid from ``lo`` to ``hi`` (default Nyquist, included) Hz."""
    return np.geomspace(lo, nyquist(dt) if hi is None else hi, n)


def request_impedance(M, B, K, f) -> np.ndarray:
    """(n, 2, 2): M s^2 + B s + K at s = j 2 pi f (N/m)."""
    s = 2j * np.pi * np.asarray(f, float)[:, None, None]
    return M[None] * s ** 2 + B[None] * s + K[None]


def port_impedance(H, f, dt) -> np.ndarray:
    """(n, 2, 2): Z_p = T H^-1 / (z - 1), z = e^{j 2 pi f T}: force over the mean velocity of a period (N s/m)."""
    z = np.exp(2j * np.pi * np.asarray(f, float) * dt)[:, None, None]
    return dt * np.linalg.inv(H) / (z - 1.0)


def passivity(lin, f=None) -> dict:
    """The smallest eigenvalue of He(Z_p) (N s/m) over ``f`` (default up to Nyquist) and where; per axis Re Z_p."""
    f = frequencies(lin.dt, lo=1e-3) if f is None else f
    Zp = port_impedance(lin.compliance(f), f, lin.dt)
    He = 0.5 * (Zp + np.conj(np.transpose(Zp, (0, 2, 1))))
    ev = np.linalg.eigvalsh(He)[:, 0]
    size = np.linalg.norm(Zp, axis=(1, 2))
    k = int(np.argmin(ev / size))
    per_axis = np.real(1.0 / np.diagonal(np.linalg.inv(Zp), axis1=1, axis2=2))    # Re of 1 / Y_p,ii
    axis_ok = [bool(np.all(per_axis[:, i] >= -PASSIVE_RTOL * size)) for i in range(2)]
    return {"min_eig_N_s_per_m": float(ev.min()), "at_Hz": float(f[int(np.argmin(ev))]),
            "passive": bool(ev[k] >= -PASSIVE_RTOL * size[k]), "passive_axis": axis_ok,
            "min_re_axis_N_s_per_m": [float(per_axis[:, i].min()) for i in range(2)],
            "at_Hz_axis": [float(f[int(np.argmin(per_axis[:, i]))]) for i in range(2)],
            "low_frequency_damping_N_s_per_m": [float(np.real(Zp[0, i, i])) for i in range(2)]}


# --- the chirp validation ----------------------------------------------------------------------

def chirp(dt: float, f0: float = CHIRP_F0, f1: float = CHIRP_F1, seconds: float = CHIRP_S,
          taper: float = CHIRP_TAPER) -> np.ndarray:
    """A logarithmic sweep from f0 to f1 Hz over ``seconds``, unit amplitude, Tukey-tapered, one value per period."""
    from scipy.signal import chirp as _chirp
    from scipy.signal.windows import tukey
    t = np.arange(int(round(seconds / dt))) * dt
    return _chirp(t, f0, seconds, f1, method="logarithmic", phi=-90.0) * tukey(t.size, taper)


def tail_periods(lin) -> int:
    """Periods of zero force after the chirp for the slowest pole to decay to DECAY."""
    r = lin.spectral_radius
    n = int(np.ceil(np.log(DECAY) / np.log(r))) if r > 0 else 1
    if n * lin.dt > TAIL_MAX_S:
        raise ValueError(f"the slowest pole (|z| = {r:.6f}) needs a tail of {n * lin.dt:.3g} s, above "
                         f"{TAIL_MAX_S:g} s: no exact frequency-response estimate")
    return n


def _linear_response(lin, u) -> np.ndarray:
    """(n, 4) outputs of the linear model for the input sequence u (n, 2), from rest."""
    from scipy.signal import dlsim
    _, y, _ = dlsim((lin.A, lin.B, lin.C, np.zeros((lin.C.shape[0], 2)), lin.dt), u)
    return y


def chirp_amplitude(lin, unit, fraction: float = CHIRP_SPEED_FRACTION) -> float:
    """Force amplitude (N) whose linear response's peak piston speed is ``fraction`` v_sgn (both axes)."""
    from scipy.signal import dlsim
    v_sgn = float(lin.pose.p_plant[_params.INDEX["v_sgn"]])
    iv = [lin.names.index(n) for n in ("v1", "v2")]
    peak = 0.0
    for a in range(2):
        u = np.zeros((unit.size, 2))
        u[:, a] = unit
        _, _, xs = dlsim((lin.A, lin.B, np.eye(lin.A.shape[0]), np.zeros((lin.A.shape[0], 2)), lin.dt), u)
        peak = max(peak, float(np.max(np.abs(xs[:, iv]))))
    return fraction * v_sgn / peak


def _etfe(y, u, a):
    """X(f) / F_a(f) over rfft bins of the position outputs y (n, >=2) for the input column a of u."""
    U = np.fft.rfft(u[:, a])
    return np.fft.rfft(y[:, :2], axis=0) / U[:, None]


def validate(lib, lin, f_lo: float = VALIDATE_F_LO, f_hi: float = VALIDATE_F_HI,
             fraction: float = CHIRP_SPEED_FRACTION) -> dict:
    """The chirp responses of the compiled simulator against the linearization ``lin`` (module docstring);
    ``fraction``: the linear response's peak piston speed over v_sgn."""
    from . import linearize as lz
    ps = lin.pose
    unit = chirp(lin.dt)
    amp = chirp_amplitude(lin, unit, fraction)
    n = unit.size + tail_periods(lin)
    freqs = np.fft.rfftfreq(n, lin.dt)
    band = (freqs >= f_lo) & (freqs <= f_hi)
    H_lin = lin.compliance(freqs[band])
    x0, xi0 = lz.x_xi_of(ps, lin.z)
    out = {"amplitude_N": amp, "speed_fraction": fraction, "periods": n, "bins": int(band.sum()),
           "band_Hz": [f_lo, f_hi], "axes": {}}
    H_sim = np.zeros((band.sum(), 2, 2), complex)
    method = 0.0
    peak_v = 0.0
    for a, axis in enumerate(("x", "y")):
        u = np.zeros((n, 2))
        u[:unit.size, a] = amp * unit
        x, xi = np.ascontiguousarray(x0.copy()), np.ascontiguousarray(xi0.copy())
        log = lz.run(lib, ps, x, xi, np.ascontiguousarray(ps.F0[None, :] + u))
        q = L.STATE.take(L.LOG.take(log, "x"), "q")
        pos = lib.fkm.batch(q=q, p=ps.p_plant) - lin.y[:2][None, :]
        peak_v = max(peak_v, float(np.max(np.abs(L.STATE.take(L.LOG.take(log, "x"), "qdot")))))
        H_sim[:, :, a] = _etfe(pos, u, a)[band]
        H_lm = _etfe(_linear_response(lin, u), u, a)[band]
        method = max(method, float(np.max(np.abs(H_lm[:, a] / H_lin[:, a, a] - 1.0))))
        r = H_lin[:, a, a] / H_sim[:, a, a]          # Z_sim / Z_lin, Z_aa = 1 / H_aa
        mag, ph = np.abs(r) - 1.0, np.degrees(np.angle(r))
        km, kp = int(np.argmax(np.abs(mag))), int(np.argmax(np.abs(ph)))
        out["axes"][axis] = {"worst_magnitude_pct": float(100 * mag[km]), "at_Hz_magnitude": float(freqs[band][km]),
                             "worst_phase_deg": float(ph[kp]), "at_Hz_phase": float(freqs[band][kp])}
    rel = np.linalg.norm(H_sim - H_lin, axis=(1, 2)) / np.linalg.norm(H_lin, axis=(1, 2))
    out["matrix_worst_relative"] = float(rel.max())
    out["method_error_relative"] = method
    out["peak_piston_speed_m_per_s"] = peak_v
    out["worst_magnitude_pct"] = max((abs(v["worst_magnitude_pct"]) for v in out["axes"].values()))
    out["worst_phase_deg"] = max((abs(v["worst_phase_deg"]) for v in out["axes"].values()))
    out["within_target"] = bool(out["worst_magnitude_pct"] <= 100 * TOL_MAG and out["worst_phase_deg"] <= TOL_PHASE_DEG)
    p = passivity(lin, frequencies(lin.dt, lo=0.01))
    out["work_at_least_damped"] = {}
    for a, axis in enumerate(("x", "y")):
        f = p["at_Hz_axis"][a]
        w_sim, w_lin = sine_work(lib, lin, a, f, amp)
        out["work_at_least_damped"][axis] = {"f_Hz": f, "min_re_Z_p_N_s_per_m": p["min_re_axis_N_s_per_m"][a],
                                             "work_sim_J": w_sim, "work_linear_J": w_lin}
    out["_freqs"], out["_H_sim"], out["_H_lin"] = freqs[band], H_sim, H_lin
    return out


def sine_work(lib, lin, axis: int, f: float, amp: float, cycles: int = SINE_CYCLES) -> tuple[float, float]:
    """(simulated, predicted) work (J) a held sinusoidal force of ``amp`` N at ``f`` Hz along ``axis`` does on the
    loop over the second half of ``cycles`` cycles, from the equilibrium: sum F_k (x_k+1 - x_k) on the compiled
    simulator, against (1/2) amp^2 Re(Y_p,ii) T per period of the linearization (Y_p = Z_p^-1: the mean power).
    Negative: the loop returns energy to the hand (not passive at f)."""
    from . import linearize as lz
    ps = lin.pose
    n = int(round(cycles / f / lin.dt))
    t = np.arange(n) * lin.dt
    u = np.zeros((n, 2))
    u[:, axis] = amp * np.sin(2 * np.pi * f * t)
    x0, xi0 = lz.x_xi_of(ps, lin.z)
    log = lz.run(lib, ps, np.ascontiguousarray(x0), np.ascontiguousarray(xi0), np.ascontiguousarray(ps.F0 + u))
    pos = lib.fkm.batch(q=L.STATE.take(L.LOG.take(log, "x"), "q"), p=ps.p_plant)
    k0 = n // 2
    work = float(u[k0:-1, axis] @ np.diff(pos[k0:, axis]))
    Yp = np.linalg.inv(port_impedance(lin.compliance([f]), [f], lin.dt)[0])[axis, axis]
    return work, float(0.5 * amp ** 2 * np.real(Yp) * lin.dt * (n - 1 - k0))


# --- the Z-width map ----------------------------------------------------------------------------

def grid_point(lib, ps, K: float, B1: float, z0=None) -> tuple[dict, object]:
    """One point of the map: the request K_clx = K_cly = K, B_cl1 = B1 (B_cl2 in the pose's ratio)."""
    from . import feasibility, linearize as lz
    from .errors import DivergenceError, InfeasibleGainsError, InfeasibleScenarioError
    b = ps.sched[L.SCHED["B_cl"]]
    pt = ps.with_request(K=K, B=(B1, B1 * b[1] / b[0]))
    rec = {"K": float(K), "B_cl1": float(B1), "B_cl2": float(B1 * b[1] / b[0])}
    try:
        feasibility.check(lib, L.REF.take(pt.ref, ("y_d1", "y_d2")), pt.sched, pt.p_ctl, "request", pt.controller)
    except InfeasibleGainsError as exc:
        rec.update(status="infeasible", reason=str(exc))
        return rec, None
    lin = None
    for start in ((z0, None) if z0 is not None else (None,)):
        try:
            lin = lz.linearize(lib, pt, start)       # from the neighbour's equilibrium, else from a settling run
            break
        except (InfeasibleScenarioError, DivergenceError) as exc:
            reason = str(exc).splitlines()[0]
    if lin is None:
        rec.update(status="no equilibrium", reason=reason)
        return rec, None
    rec["spectral_radius"] = lin.spectral_radius
    if not lin.stable:
        rec.update(status="unstable")
        return rec, lin
    p = passivity(lin, frequencies(lin.dt, lo=0.01))
    rec.update(p)
    rec["status"] = "passive" if all(p["passive_axis"]) else "not passive"
    return rec, lin


def zwidth_map(lib, ps, K_values, B_values, progress=None) -> list[dict]:
    """The map of :func:`grid_point` over K_values x B_values (each row continues from its neighbour's equilibrium)."""
    rows = []
    for K in K_values:
        z0 = None
        for B1 in B_values:
            rec, lin = grid_point(lib, ps, K, B1, z0)
            if lin is not None:
                z0 = lin.z
            rows.append(rec)
            if progress:
                progress(rec)
    return rows


STATUS_CODE = {"passive": "P", "not passive": "n", "unstable": "U", "infeasible": "-", "no equilibrium": "?"}


def map_table(rows, controller: str) -> str:
    """The map as text: one row per K, one column per B_cl1; each cell the status code and, where computed,
    the smallest Re Z_p over both axes (N s/m)."""
    Ks, Bs = sorted({r["K"] for r in rows}), sorted({r["B_cl1"] for r in rows})
    cell = {(r["K"], r["B_cl1"]): r for r in rows}
    lines = [f"Z-width map, {controller}: " + ", ".join(f"{c} {s}" for s, c in STATUS_CODE.items())
             + "; the number: min Re Z_p over both axes up to Nyquist (N s/m)",
             "K (N/m) \\ B_cl1 (N s/m)".ljust(24) + "".join(f"{b:>10.0f}" for b in Bs)]
    for K in Ks:
        txt = []
        for B in Bs:
            r = cell[(K, B)]
            v = f" {min(r['min_re_axis_N_s_per_m']):.0f}" if "min_re_axis_N_s_per_m" in r else ""
            txt.append(f"{STATUS_CODE[r['status']] + v:>10s}")
        lines.append(f"{K:<24.0f}" + "".join(txt))
    return "\n".join(lines) + "\n"


# --- figures ------------------------------------------------------------------------------------

def plot_impedance(lin, M, B, K, path, validation=None):
    """|Z| and arg Z per axis against the request M s^2 + B s + K, to Nyquist, the chirp estimate if given; third
    column: the coupling, |(H^-1)_xy| and |(H^-1)_yx| of the 2x2 impedance matrix against the request's off-diagonal,
    and Re Z_p,ii (the port's damping per axis, passive where >= 0)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    f = frequencies(lin.dt)
    H = lin.compliance(f)
    Z = 1.0 / np.diagonal(H, axis1=1, axis2=2)
    Zm = np.linalg.inv(H)
    Rm = request_impedance(M, B, K, f)
    R = np.diagonal(Rm, axis1=1, axis2=2)
    Zp = port_impedance(H, f, lin.dt)
    re_p = np.real(1.0 / np.diagonal(np.linalg.inv(Zp), axis1=1, axis2=2))
    fig, ax = plt.subplots(2, 3, figsize=(15, 6), sharex=True)
    for i, axis in enumerate(("x", "y")):
        ax[0, i].loglog(f, np.abs(Z[:, i]), label="linearized loop")
        ax[0, i].loglog(f, np.abs(R[:, i]), "k--", label="request M s^2 + B s + K")
        ax[1, i].semilogx(f, np.degrees(np.unwrap(np.angle(Z[:, i]))))
        ax[1, i].semilogx(f, np.degrees(np.unwrap(np.angle(R[:, i]))), "k--")
        if validation is not None:
            fv = validation["_freqs"]
            Zs = 1.0 / validation["_H_sim"][:, i, i]
            ax[0, i].loglog(fv, np.abs(Zs), ".", ms=2, label="chirp, compiled simulator")
            ax[1, i].semilogx(fv, np.degrees(np.unwrap(np.angle(Zs))), ".", ms=2)
        ax[0, i].set_title(f"Z_{axis}{axis} = F_{axis} / X_{axis} ({lin.pose.controller})")
        ax[0, i].set_ylabel("|Z| (N/m)")
        ax[1, i].set_ylabel("arg Z (deg)")
    ax[0, 2].loglog(f, np.abs(Zm[:, 0, 1]), label="|Z_xy| (loop)")
    ax[0, 2].loglog(f, np.abs(Zm[:, 1, 0]), label="|Z_yx| (loop)")
    ax[0, 2].loglog(f, np.abs(Rm[:, 0, 1]), "k--", label="|request_xy|")
    ax[0, 2].set_title("coupling: the 2x2 impedance matrix H^-1")
    ax[0, 2].set_ylabel("|Z| (N/m)")
    ax[1, 2].semilogx(f, re_p[:, 0], label="x")
    ax[1, 2].semilogx(f, re_p[:, 1], label="y")
    ax[1, 2].axhline(0.0, color="k", lw=0.8)
    ax[1, 2].set_yscale("symlog", linthresh=10.0)
    ax[1, 2].set_ylabel("Re Z_p,ii (N s/m)")
    ax[1, 2].set_title("port damping per axis (passive where >= 0)")
    for a in ax.ravel():
        a.grid(True, which="both", alpha=0.3)
    for a in ax[1]:
        a.set_xlabel("f (Hz)")
    ax[0, 0].legend(fontsize=8)
    ax[0, 2].legend(fontsize=8)
    ax[1, 2].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


STATUS_STYLE = {"passive": ("o", "tab:green"), "not passive": ("x", "tab:red"), "unstable": ("s", "black"),
                "infeasible": (".", "tab:gray"), "no equilibrium": ("^", "tab:orange")}


def plot_map(rows, controller, path):
    """The Z-width map: one marker per request, by status."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for st, (mk, col) in STATUS_STYLE.items():
        pts = [(r["K"], r["B_cl1"]) for r in rows if r["status"] == st]
        if pts:
            ax.scatter(*zip(*pts, strict=True), marker=mk, color=col, label=st)
    ax.set_xlabel("K_clx = K_cly (N/m)")
    ax.set_ylabel("B_cl1 (N s/m; B_cl2 in the pose's ratio)")
    ax.set_title(f"Z-width, {controller}: Re Z_p >= 0 per axis up to Nyquist", fontsize=10)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# --- command line -------------------------------------------------------------------------------

class ArgumentError(ValueError):
    """A command-line value outside its bound (one line)."""


def parse_grid(text: str, name: str, lo_bound: float, hi_bound: float):
    """``lo:hi:n`` (or one value) -> values; refused in one line naming the value and the bound."""
    parts = text.split(":")
    try:
        if len(parts) == 1:
            lo = hi = float(parts[0])
            n = 1
        elif len(parts) == 3:
            lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
        else:
            raise ValueError
    except ValueError:
        raise ArgumentError(f"{name} = {text!r}: expected lo:hi:n or one value") from None
    for label, v in (("lo", lo), ("hi", hi)):
        if not (np.isfinite(v) and lo_bound < v <= hi_bound):
            raise ArgumentError(f"{name} = {text!r}: {label} = {v:g} must be in ({lo_bound:g}, {hi_bound:g}]")
    if hi < lo:
        raise ArgumentError(f"{name} = {text!r}: hi = {hi:g} must be >= lo = {lo:g}")
    if not 1 <= n <= GRID_MAX:
        raise ArgumentError(f"{name} = {text!r}: n = {n} must be in [1, {GRID_MAX}]")
    return np.linspace(lo, hi, n) if n > 1 else np.array([lo])


def parse_load(text: str):
    from .scenario import F_MAX
    try:
        F = [float(v) for v in text.split(",")]
    except ValueError:
        raise ArgumentError(f"--load = {text!r}: expected Fx,Fy in N") from None
    if len(F) != 2:
        raise ArgumentError(f"--load = {text!r}: expected two values Fx,Fy in N")
    for nm, v in zip(("Fx", "Fy"), F, strict=True):
        if not (np.isfinite(v) and abs(v) <= F_MAX):
            raise ArgumentError(f"--load = {text!r}: |{nm}| = {abs(v):g} N must be <= {F_MAX:g} N (scenario.F_MAX)")
    return np.array(F)


def _public(d: dict) -> dict:
    return {k: v for k, v in d.items() if not k.startswith("_")}


class _Parser(argparse.ArgumentParser):
    """argparse with its errors in one line (the project's rule for bad input)."""

    def error(self, message):
        self.exit(2, f"zwidth: {message} (python -m birthsim.zwidth --help)\n")


VALUE_OPTIONS = ("--K", "--B", "--load", "--t", "--speed-fraction")     # their values may start with '-'


def join_negative_values(argv: list[str]) -> list[str]:
    """``--K -5:100:3`` -> ``--K=-5:100:3`` (argparse takes a token starting with '-' and a digit for an
    option): so that a negative value reaches its option's check and is refused with its bound."""
    out, i = [], 0
    while i < len(argv):
        tok = argv[i]
        nxt = argv[i + 1] if i + 1 < len(argv) else ""
        if tok in VALUE_OPTIONS and len(nxt) > 1 and nxt[0] == "-" and (nxt[1].isdigit() or nxt[1] == "."):
            out.append(f"{tok}={nxt}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


def main(argv=None) -> int:
    argv = join_negative_values(list(sys.argv[1:] if argv is None else argv))
    ap = _Parser(prog="python -m birthsim.zwidth", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--controller", default="all", help="a controller of the table or 'all' (default)")
    ap.add_argument("--scenario", default="disturbance", help="scenario of the pose (default: disturbance, 7.2)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scenario override")
    ap.add_argument("--t", default="0", help="time of the scenario whose reference and schedule are the pose (s)")
    ap.add_argument("--load", default="0,0", help="constant force of the equilibrium Fx,Fy (N; default unloaded; "
                    "a negative first value as --load -50,50 or --load=-50,50)")
    ap.add_argument("--K", default=None, help=f"Z-width grid of K_clx = K_cly, lo:hi:n (N/m; default "
                    f"{K_GRID[0]:g}:{K_GRID[1]:g}:{K_GRID[2]})")
    ap.add_argument("--B", default=None, help=f"Z-width grid of B_cl1, lo:hi:n (N s/m; default "
                    f"{B_GRID[0]:g}:{B_GRID[1]:g}:{B_GRID[2]})")
    ap.add_argument("--no-map", action="store_true", help="the impedance at the pose only, no Z-width map")
    ap.add_argument("--validate", action="store_true", help="chirp responses of the compiled simulator against "
                    "the linearization, in place of the map; exit 1 when a controller is outside 5 %% / 5 deg up to "
                    "20 Hz")
    ap.add_argument("--speed-fraction", default=str(CHIRP_SPEED_FRACTION),
                    help=f"chirp amplitude: the linear response's peak piston speed over v_sgn (default "
                         f"{CHIRP_SPEED_FRACTION:g}; in (0, {SPEED_FRACTION_MAX:g}])")
    ap.add_argument("--out", default=str(OUT), help=f"output folder (default {OUT})")
    a = ap.parse_args(argv)
    import birthsim
    from . import feasibility, linearize as lz, scenario
    from .errors import ScenarioError
    from .scenario import DURATION_MAX, K_CL_MAX, B_CL_MAX
    try:
        controllers = controller_table.select(a.controller)
        try:
            t = float(a.t)
        except ValueError:
            raise ArgumentError(f"--t = {a.t!r}: expected a time in s") from None
        if not (np.isfinite(t) and 0 <= t <= DURATION_MAX):
            raise ArgumentError(f"--t = {a.t!r}: must be in [0, {DURATION_MAX:g}] s")
        F0 = parse_load(a.load)
        try:
            fraction = float(a.speed_fraction)
        except ValueError:
            raise ArgumentError(f"--speed-fraction = {a.speed_fraction!r}: expected a number") from None
        if not (np.isfinite(fraction) and 0 < fraction <= SPEED_FRACTION_MAX):
            raise ArgumentError(f"--speed-fraction = {a.speed_fraction!r}: must be in (0, {SPEED_FRACTION_MAX:g}]")
        K_values = parse_grid(a.K or f"{K_GRID[0]}:{K_GRID[1]}:{K_GRID[2]}", "--K", 0.0, K_CL_MAX)
        B_values = parse_grid(a.B or f"{B_GRID[0]}:{B_GRID[1]}:{B_GRID[2]}", "--B", 0.0, B_CL_MAX)
        out = Path(a.out)
        if out.exists() and not out.is_dir():
            raise ArgumentError(f"--out {out}: {out} is a file, not a folder")
        sc = scenario.load(a.scenario, a.set)
        if t >= sc.scenario.duration:
            raise ArgumentError(f"--t = {t:g} s must be below the scenario's duration {sc.scenario.duration:g} s")
    except (ArgumentError, controller_table.UnknownControllerError, ScenarioError) as exc:
        print(f"zwidth: {exc}", file=sys.stderr)
        return 2
    lib = birthsim.load()
    if not lib.generated:
        print("zwidth: needs the compiled library (make codegen)", file=sys.stderr)
        return 2
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"zwidth: --out {out}: {exc.strerror}", file=sys.stderr)
        return 2
    report = {"scenario": sc.name, "t_s": t, "load_N": F0.tolist(), "controllers": {}}
    failed = False
    for c in controllers:
        try:
            ps = lz.pose(lib, sc, c, t, F0)
            feasibility.check(lib, L.REF.take(ps.ref, ("y_d1", "y_d2")), ps.sched, ps.p_ctl,
                              f"{sc.name} at t = {t:g} s", c)
            lin = lz.linearize(lib, ps)
        except Exception as exc:                  # noqa: BLE001 - one line per controller, the others go on
            print(f"zwidth: {c}: {str(exc).splitlines()[0]}", file=sys.stderr)
            failed = True
            continue
        M, B, K = lz.cartesian_request(lib, ps)
        rec = {"request": {"M_cart_kg": M.tolist(), "B_cart_N_s_per_m": B.tolist(), "K_cart_N_per_m": K.tolist(),
                           "sched": dict(zip(L.SCHED.names, ps.sched.tolist(), strict=True))},
               "equilibrium": dict(zip(lin.names, lin.z.tolist(), strict=True)), "newton_steps": lin.newton_steps,
               "spectral_radius": lin.spectral_radius,
               "dc_compliance_m_per_N": lin.dc_compliance().tolist(),
               "dc_compliance_times_K_cart": (lin.dc_compliance() @ K).tolist(),
               "passivity": passivity(lin, frequencies(lin.dt, lo=0.01))}
        print(f"{c}: {len(lin.names)} states, spectral radius {lin.spectral_radius:.6f}, DC compliance x K_cart = "
              f"{np.array2string(lin.dc_compliance() @ K, precision=4)}; min Re Z_p per axis "
              f"{', '.join(f'{v:.4g}' for v in rec['passivity']['min_re_axis_N_s_per_m'])} N s/m", flush=True)
        val = None
        if a.validate:
            val = validate(lib, lin, fraction=fraction)
            rec["validation"] = _public(val)
            failed |= not val["within_target"]
            print(f"  chirp vs linearization, {val['band_Hz'][0]:g}-{val['band_Hz'][1]:g} Hz ({val['bins']} bins, "
                  f"{val['amplitude_N']:.3g} N): worst |Z| {val['worst_magnitude_pct']:.2f} %, worst phase "
                  f"{val['worst_phase_deg']:.2f} deg (x: {val['axes']['x']['worst_magnitude_pct']:.2f} % / "
                  f"{val['axes']['x']['worst_phase_deg']:.2f} deg, y: {val['axes']['y']['worst_magnitude_pct']:.2f}"
                  f" % / {val['axes']['y']['worst_phase_deg']:.2f} deg); method error "
                  f"{val['method_error_relative']:.1e}; "
                  + ("within" if val["within_target"] else "OUTSIDE") + " 5 % / 5 deg", flush=True)
            for axis, w in val["work_at_least_damped"].items():
                print(f"  {axis}: a sinusoidal push at {w['f_Hz']:.3g} Hz (Re Z_p = "
                      f"{w['min_re_Z_p_N_s_per_m']:.4g} N s/m there) does {w['work_sim_J']:.4g} J on the "
                      f"simulated loop over {SINE_CYCLES // 2} cycles (linearization: {w['work_linear_J']:.4g} J)",
                      flush=True)
        plot_impedance(lin, M, B, K, out / f"impedance_{c}.png", val)
        if not a.no_map and not a.validate:
            rows = zwidth_map(lib, ps, K_values, B_values)
            rec["zwidth_map"] = rows
            plot_map(rows, c, out / f"zwidth_{c}.png")
            (out / f"zwidth_{c}.txt").write_text(map_table(rows, c))
            counts = {s: sum(r["status"] == s for r in rows) for s in STATUS_STYLE}
            print("  Z-width map: " + ", ".join(f"{n} {s}" for s, n in counts.items() if n), flush=True)
        report["controllers"][c] = rec
    (out / "zwidth.json").write_text(json.dumps(report, indent=1))
    print(f"zwidth: {out / 'zwidth.json'} and the figures in {out}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
