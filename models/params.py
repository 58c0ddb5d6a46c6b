"""The parameter table: every physical number the models use, in one place.

Each entry has a unit, a default, bounds, a one-line doc and a source:

- ``paper T1`` / ``paper T3``: Herzig et al. (2018), Table 1 / Table 3;
- ``paper s7``: the gains quoted in section 7 of the paper;
- ``NOTES n``: ``docs/NOTES.md`` section n (what the paper leaves out);
- ``derived``: computed here from other published data (the derivation is in the doc).

The packing order of the vector ``p`` that every generated function takes is the
order of :data:`PARAMS` below; it is recorded in ``generated/manifest.json`` and any
change regenerates the code.  Parameters prefixed ``ctl_`` are only read by the
controllers, so that a plant/controller model mismatch can be studied by passing two
different vectors.

This module is pure Python (no CasADi), so the runtime can validate parameters
without the symbolic toolchain.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np


class ParameterError(ValueError):
    """A parameter name or value that the table refuses."""


@dataclass(frozen=True)
class Param:
    name: str
    unit: str
    default: float
    lo: float
    hi: float
    doc: str
    source: str
    choices: tuple[float, ...] = ()     # a switch: the only values allowed (inside [lo, hi])

    def check(self, value: float) -> float:
        if isinstance(value, (bool, np.bool_, str, bytes)):
            raise ParameterError(f"parameter {self.name!r}: {value!r} is not a number")
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ParameterError(f"parameter {self.name!r}: {value!r} is not a number") from None
        if not math.isfinite(v):
            raise ParameterError(f"parameter {self.name!r}: {v} is not finite")
        if not (self.lo <= v <= self.hi):
            raise ParameterError(
                f"parameter {self.name!r} = {v:g} {self.unit} is outside its bounds "
                f"[{self.lo:g}, {self.hi:g}] {self.unit}")
        if self.choices and v not in self.choices:
            raise ParameterError(
                f"parameter {self.name!r} = {v:g} is a switch: one of {', '.join(f'{c:g}' for c in self.choices)}")
        return v


_ROD_PERIM_1 = math.pi * 10e-3   # circular rod, diameter 10 mm (paper T1)
_ROD_PERIM_2 = 4 * 9e-3          # square rod 9 mm x 9 mm (paper T1)

PARAMS: tuple[Param, ...] = (
    # --- mechanics (paper Table 3) -------------------------------------------------
    Param("M", "kg", 2.0, 0.05, 50.0, "end-effector point mass at O2 (section 3.2)", "paper T3"),
    Param("g", "m/s^2", 9.81, 0.0, 20.0, "gravity, acting along -y of R0", "paper T3"),
    Param("F_c1", "N", 15.0, 0.0, 500.0, "Coulomb friction, cylinder 1 (vertical)", "paper T3"),
    Param("F_c2", "N", 15.0, 0.0, 500.0, "Coulomb friction, cylinder 2 (horizontal)", "paper T3"),
    Param("F_v1", "N s/m", 50.0, 0.0, 5000.0, "viscous friction, cylinder 1", "paper T3"),
    Param("F_v2", "N s/m", 50.0, 0.0, 5000.0, "viscous friction, cylinder 2", "paper T3"),
    # --- plant friction law: eq. (9) or LuGre (NOTES 6; plant only, the controllers keep eq. 9) ----
    # LuGre (Canudas de Wit, Olsson, Astrom, Lischinsky, IEEE TAC 40(3) 1995, 419-425), per cylinder i:
    #   dz/dt = v - sigma0 |v| z / g(v),  g(v) = F_c + (F_s - F_c) exp(-(v / v_s)^2),
    #   F_f = sigma0 z + sigma1 dz/dt + sigma2 v,
    # with F_c = F_ci and sigma2 = F_vi of eq. (9): NOTES 6 builds its LuGre set on the paper's F_c, F_v
    # (sigma2 = 50 N s/m = F_v), so at steady sliding well above v_s the LuGre force is eq. (9)'s and a
    # sweep of F_ci or F_vi moves both laws alike.  models/dynamics.py, models/plant.py (the step).
    Param("friction_lugre", "-", 0.0, 0.0, 1.0,
          "plant friction law (a switch): 0 = eq. (9), Coulomb with tanh(v / v_sgn) + viscous (the paper's); "
          "1 = LuGre with the bristle states zb1, zb2 (stick-slip, breakaway at F_si)",
          "own choice (paper s8.1, s9: future work; NOTES 6)", choices=(0.0, 1.0)),
    Param("F_s1", "N", 20.0, 0.0, 500.0,
          "LuGre static (breakaway) friction, cylinder 1; >= F_c1 (checked when friction_lugre = 1)", "NOTES 6 [est]"),
    Param("F_s2", "N", 20.0, 0.0, 500.0,
          "LuGre static (breakaway) friction, cylinder 2; >= F_c2 (checked when friction_lugre = 1)", "NOTES 6 [est]"),
    Param("v_s", "m/s", 0.01, 1e-5, 1.0, "LuGre Stribeck velocity (both cylinders)", "NOTES 6 [est]"),
    Param("sigma0", "N/m", 2e5, 1e3, 1e7, "LuGre bristle stiffness (both cylinders)", "NOTES 6 [est]"),
    Param("sigma1", "N s/m", 1000.0, 0.0, 5000.0,
          "LuGre bristle damping (both cylinders; NOTES 6: 600-1300, about critical for 2 kg); explicit in the "
          "plant's RK4 step: stable while h (sigma1 + F_vi) / M_ii(q) stays well below 2.8 (models/plant.py "
          "split_step)",
          "NOTES 6 [est]"),
    Param("S_p1", "m^2", 4.91e-4, 1e-5, 1e-2, "piston area, chamber P of cylinder 1", "paper T3"),
    Param("S_n1", "m^2", 4.12e-4, 1e-5, 1e-2, "annular area, chamber N of cylinder 1", "paper T3"),
    Param("S_p2", "m^2", 4.91e-4, 1e-5, 1e-2, "piston area, chamber P of cylinder 2", "paper T3"),
    Param("S_n2", "m^2", 4.10e-4, 1e-5, 1e-2, "annular area, chamber N of cylinder 2", "paper T3"),
    Param("d3", "m", 0.644, 0.1, 2.0, "link length d3 of Table 2", "paper T3"),
    Param("d6", "m", 0.4775, 0.1, 2.0, "link length d6 of Table 2", "paper T3"),
    Param("k1", "m", 0.457, 0.0, 2.0, "offset r4 = y1 + k1 (eq. 10)", "paper T3"),
    Param("k2", "m", 0.250, 0.0, 2.0, "offset r2 = y2 + k2 (eq. 10)", "paper T3"),
    Param("l1", "m", 0.2, 0.01, 2.0, "stroke of cylinder 1 (Table 3 prints m^2: a slip)", "paper T1/T3, NOTES 1"),
    Param("l2", "m", 0.4, 0.01, 2.0, "stroke of cylinder 2 (Table 3 prints m^2: a slip)", "paper T1/T3, NOTES 1"),
    Param("gamma3", "rad", 0.7401, -math.pi, math.pi,
          "constant angle gamma_3 of eqs. (2), (4) (Table 3 calls it gamma_5: a slip)", "paper T3, NOTES 1"),
    # --- thermodynamics (paper Table 3, NOTES 1) -----------------------------------
    Param("r", "J/(kg K)", 287.0, 200.0, 400.0, "specific gas constant of air", "paper T3"),
    Param("gamma", "-", 1.4, 1.0, 1.7, "heat capacity ratio of air", "paper T3"),
    Param("T_env", "K", 298.0, 200.0, 400.0, "environment temperature", "paper T3"),
    Param("T_s", "K", 298.0, 200.0, 400.0, "supply air temperature (taken = T_env)", "paper T3, NOTES 1"),
    Param("P_atm", "Pa", 1.0e5, 5e4, 1.2e5, "atmospheric pressure", "paper T3"),
    Param("V0_p1", "m^3", 5e-6, 1e-7, 1e-4, "dead volume of chamber P1", "NOTES 1 [est]"),
    Param("V0_n1", "m^3", 5e-6, 1e-7, 1e-4, "dead volume of chamber N1", "NOTES 1 [est]"),
    Param("V0_p2", "m^3", 5e-6, 1e-7, 1e-4, "dead volume of chamber P2", "NOTES 1 [est]"),
    Param("V0_n2", "m^3", 5e-6, 1e-7, 1e-4, "dead volume of chamber N2", "NOTES 1 [est]"),
    Param("h", "W/(m^2 K)", 30.0, 0.0, 500.0, "convective heat transfer coefficient of eq. (11)", "NOTES 1 [est]"),
    Param("D_bore", "m", 25e-3, 5e-3, 0.2, "piston (bore) diameter, both cylinders", "paper T1"),
    Param("rod_perim1", "m", _ROD_PERIM_1, 0.0, 0.5, "rod perimeter, cylinder 1 (round, 10 mm)", "paper T1, derived"),
    Param("rod_perim2", "m", _ROD_PERIM_2, 0.0, 0.5, "rod perimeter, cylinder 2 (square, 9 mm)", "paper T1, derived"),
    # --- numerical treatment of the plant ------------------------------------------
    Param("v_sgn", "m/s", 2e-3, 1e-6, 1.0,
          "plant friction: sgn(v) is replaced by tanh(v / v_sgn) (finite at v = 0)", "own choice"),
    Param("k_stop", "N/m", 1e6, 0.0, 1e9, "stroke end stop: penalty stiffness beyond +/- l/2", "own choice"),
    Param("b_stop", "N s/m", 500.0, 0.0, 1e6, "stroke end stop: penalty damping while in contact", "own choice"),
    Param("valve_gain", "-", 1.0, 0.1, 10.0,
          "plant only: scale of every servovalve mass flow of the map (a valve stronger or weaker than "
          "the controllers' map)",
          "own choice (model-error studies)"),
    Param("tau_valve", "s", 1.4e-3, 0.0, 0.1, "servovalve spool lag (first order), rig model", "NOTES 1 [pub]"),
    # --- control model and controller (section 4, section 7) ------------------------
    Param("ctl_k", "-", 1.2, 1.0, 1.7, "polytropic coefficient k of the control model (13)", "NOTES 1, 4"),
    Param("ctl_T", "K", 298.0, 200.0, 400.0, "constant air temperature T of the control model (13)",
          "paper s4 (= T_env)"),
    Param("ctl_v_sgn", "m/s", 2e-3, 1e-6, 1.0,
          "controller friction compensation: sgn(v) -> tanh(v / ctl_v_sgn) (= the plant's v_sgn: one friction "
          "model, as in the paper's simulations)",
          "own choice"),
    Param("ctl_imp_friction", "-", 1.0, 0.0, 1.0,
          "impedance controller: fraction of the friction model (9) compensated in its force reference "
          "(1 = all, 0 = none)",
          "own choice (Fig. 7 not in the text)"),
    Param("ctl_full_bw_ratio", "-", 2.0, 1.0, 100.0,
          "full-model controller: required ratio of the force-loop rate min(C3, C7) to the mechanical natural "
          "frequency sqrt(K/M) (time-scale separation; tuning.cartesian_feasibility)", "own choice"),
    Param("ctl_full_Ki", "1/s^2", 3000.0, 0.0, 1e7,
          "full-model controller: integral gain of both force loops (the paper's K_i3, K_i7 = 1500 for its designs); "
          "its exact feedforward dF*/dt leaves the integrator only the chamber-model mismatch to reject",
          "own choice, tuned on the tracking scenario (docs/findings.md)"),
    Param("ctl_obs_bw", "1/s", 200.0, 1.0, 1000.0,
          "external-force observer (models/observer.py): bandwidth K_O of the estimate F_hat, dF_hat/dt = "
          "K_O (F_e - F_hat); velocity noise enters F_hat with gain K_O M, a force ramp lags by (dF/dt) / K_O; "
          "<= 1000 keeps K_O T <= 1 at the 1 ms control period (the discrete update is stable for K_O T < 2)",
          "own choice (De Luca, Mattone, ICRA 2005; trade-off measured in docs/findings.md)"),
    Param("ctl_full_obs", "-", 1.0, 0.0, 1.0,
          "full-model controller (a switch): 1 = dF*/dt along the model with the observed external force "
          "F_hat (the rendered dynamics M e'' + B e' + K e = F_e), 0 = along the model with no external force "
          "(the integrator then cancels the spurious acceleration under a push)",
          "own choice (paper s9: an observer of the external force)", choices=(0.0, 1.0)),
    Param("ctl_bs_obs", "-", 0.0, 0.0, 1.0,
          "the paper's backstepping controller (a switch, an option): 1 = dF*/dt along its model (21) with the "
          "observed external force J^T F_hat (models/observer.py), 0 = the paper's design (no external force)",
          "own choice (paper s9: an observer of the external force)", choices=(0.0, 1.0)),
    # --- anti-windup of the force integrators (models/antiwindup.py: conditional integration) ------------
    Param("ctl_antiwindup", "-", 1.0, 0.0, 2.0,
          "every controller (a switch): 1 = its force integrators xi1, xi2 are held while integrating would drive "
          "a saturated valve or a piston on its end stop further into the limit (models/antiwindup.py); "
          "2 = likewise, but for saturation only while every valve the integrator moves is clipped; "
          "0 = they always integrate (the paper's laws)",
          "own choice (Astrom, Hagglund, Advanced PID Control, 2006, s3.5: conditional integration)",
          choices=(0.0, 1.0, 2.0)),
    Param("ctl_aw_stop_margin", "m", 1e-3, 0.0, 0.02,
          "anti-windup: a measured position within this of a stroke end (+/- l_i/2) counts as on the end stop; "
          "the last millimetre of the stroke, where the plant's stops act (models/dynamics.py end_stop_forces); a "
          "static position error of the sensing moves where the rule engages by as much",
          "own choice"),
    Param("ctl_aw_q_tol", "-", 1e-6, 1e-12, 0.1,
          "anti-windup: a valve counts as saturated where |q_req - q_sat| > ctl_aw_q_tol |q_sat|, far above the "
          "rounding of the inverse map's q_sat = (q / q_max) q_max (1e-16 relative) and far below a clip that "
          "matters",
          "own choice"),
    Param("C3", "1/s", 150.0, 1e-3, 1e5, "backstepping gain, F_pneu2 error (31)", "paper s7"),
    Param("C4", "1/s", 200.0, 1e-3, 1e5, "backstepping gain, K_pneu2 error (36)", "paper s7"),
    Param("Ki3", "1/s^2", 1500.0, 0.0, 1e7, "integral gain on z3 (31)", "paper s7"),
    Param("C7", "1/s", 150.0, 1e-3, 1e5, "backstepping gain, F_pneu1 error (47)", "paper s7"),
    Param("C8", "1/s", 200.0, 1e-3, 1e5, "backstepping gain, K_pneu1 error (52)", "paper s7"),
    Param("Ki7", "1/s^2", 1500.0, 0.0, 1e7, "integral gain on z7 (47) (the paper's 'K_i8' in s7 is K_i7)", "paper s7"),
)

NAMES: tuple[str, ...] = tuple(q.name for q in PARAMS)
INDEX: dict[str, int] = {n: i for i, n in enumerate(NAMES)}
BY_NAME: dict[str, Param] = {q.name: q for q in PARAMS}
N_PARAMS = len(PARAMS)


def defaults() -> np.ndarray:
    """The default parameter vector, in packing order."""
    return np.array([q.default for q in PARAMS], dtype=float)


def lookup(name: str) -> Param:
    try:
        return BY_NAME[name]
    except KeyError:
        raise ParameterError(f"unknown parameter {name!r}; known: {', '.join(NAMES)}") from None


def pack(overrides: Mapping[str, float] | None = None, base: np.ndarray | None = None) -> np.ndarray:
    """A validated parameter vector: ``base`` (defaults if None) with ``overrides`` applied."""
    p = defaults() if base is None else validate(base)
    for name, value in (overrides or {}).items():
        p[INDEX[lookup(name).name]] = lookup(name).check(value)
    check_consistency(p)
    return p


def validate(p: Iterable[float]) -> np.ndarray:
    """Check a full vector: its length and every entry against its bounds."""
    arr = np.asarray(p, dtype=float).reshape(-1)
    if arr.size != N_PARAMS:
        raise ParameterError(f"parameter vector has {arr.size} entries, expected {N_PARAMS}")
    for q, v in zip(PARAMS, arr, strict=True):
        q.check(v)
    check_consistency(arr)
    return arr.copy()


def check_consistency(p: np.ndarray) -> None:
    """Relations between parameters that single bounds cannot express."""
    v = dict(zip(NAMES, p, strict=True))
    for i in ("1", "2"):
        if not v["S_n" + i] < v["S_p" + i]:
            raise ParameterError(
                f"S_n{i} = {v['S_n' + i]:g} m^2 must be smaller than S_p{i} = {v['S_p' + i]:g} m^2 (rod side)")
    if v["friction_lugre"] == 1.0:     # LuGre only: under eq. (9) F_si is not read (sweeps draw F_ci > F_si)
        for i in ("1", "2"):
            if not v["F_c" + i] > 0:
                raise ParameterError(
                    f"F_c{i} = {v['F_c' + i]:g} N must be positive under friction_lugre = 1 (the bristle rate "
                    f"divides by g(v), which tends to F_c{i} at speed)")
            if not v["F_s" + i] >= v["F_c" + i]:
                raise ParameterError(
                    f"F_s{i} = {v['F_s' + i]:g} N must be at least F_c{i} = {v['F_c' + i]:g} N under "
                    f"friction_lugre = 1 (static friction above the Coulomb level)")


def as_dict(p: np.ndarray) -> dict[str, float]:
    return {n: float(x) for n, x in zip(NAMES, np.asarray(p).reshape(-1), strict=True)}


PARAM_FILE_MAX = 1 << 20     # bytes: a parameter file names at most the ~100 parameters, a few KB  [own]


def load_toml(path: str | Path, base: np.ndarray | None = None) -> np.ndarray:
    """Parameters from a TOML file: a table ``[params]`` (or top-level keys) of name = value."""
    path = Path(path)
    try:                    # a regular file (not a device or a FIFO, which would never end), capped, UTF-8 text
        if path.exists() and not path.is_file():
            raise ParameterError(f"{path}: a parameter file must be a regular file; this is not one")
        if path.exists() and path.stat().st_size > PARAM_FILE_MAX:
            raise ParameterError(f"{path}: {path.stat().st_size} bytes is above the cap of {PARAM_FILE_MAX} bytes "
                                 f"for a parameter file (birthsim_models.params.PARAM_FILE_MAX)")
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ParameterError(f"{path}: a parameter file must be UTF-8 text; byte at offset {exc.start} is not") \
            from None
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ParameterError(f"{path}: cannot read parameter file: {exc}") from None
    if "params" in data:
        outside = [k for k in data if k != "params"]
        if outside:
            raise ParameterError(f"{path}: key(s) {', '.join(map(repr, outside))} outside [params]")
        table = data["params"]
    else:
        table = data
    if not isinstance(table, dict):
        raise ParameterError(f"{path}: [params] must be a table of name = value")
    for key, val in table.items():
        if isinstance(val, dict):
            raise ParameterError(f"{path}: parameter {key!r} must be a number, got a table")
        if key not in BY_NAME:
            raise ParameterError(f"{path}: unknown parameter {key!r}")
    return pack(table, base)


# --- servovalve map synthesis (NOTES 2) -------------------------------------------
# These numbers are read only by the map synthesis (``make valve-map``), which writes
# the characterization map file; the simulation and the controllers use that file.
# The supply pressure is one of them: the map is the valve at its supply (NOTES 1:
# 7 bar absolute, the paper's "6 bar" of Table 1), so a rig at another supply pressure
# needs its own map (measured, or synthesized with another P_s).
VALVE_SYNTH: tuple[Param, ...] = (
    Param("C_max", "m^3/(s Pa)", 4.5e-9, 1e-11, 1e-6,
          "ISO 6358 sonic conductance at full opening (1/4 size data scaled to 100 l/min)", "NOTES 2 [est]"),
    Param("b_crit", "-", 0.23, 0.0, 0.99, "ISO 6358 critical pressure ratio", "NOTES 2 [pub]"),
    Param("rho0", "kg/m^3", 1.185, 0.5, 2.0, "ISO 6358 reference density", "NOTES 2 [pub]"),
    Param("T0", "K", 293.15, 250.0, 350.0, "ISO 6358 reference temperature", "NOTES 2 [pub]"),
    Param("C_leak", "m^3/(s Pa)", 1.2e-10, 0.0, 1e-8,
          "leak conductance per metering edge (7 l/min maximum leakage)", "NOTES 2 [est]"),
    Param("lam_ratio", "-", 0.995, 0.9, 0.9999,
          "pressure ratio above which the flow function is continued linearly (laminar patch)", "NOTES 2"),
    Param("slope_min", "kg/(s V)", 1e-8, 0.0, 1e-5,
          "small slope added in voltage so that each row is strictly increasing (NOTES 2: dead band)", "NOTES 2"),
    Param("P_s", "Pa", 7.0e5, 1.5e5, 1.2e6, "supply pressure the map is synthesized for", "NOTES 1"),
    Param("P_atm", "Pa", 1.0e5, 5e4, 1.2e5, "exhaust (atmospheric) pressure", "paper T3"),
    Param("T_s", "K", 298.0, 200.0, 400.0, "upstream temperature for both edges (the map is 2-D)", "paper T3"),
)
