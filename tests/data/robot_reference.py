"""Every generated function of today's library at seeded points of its domain: ``robot_reference.npz``.

The reference that the models generated from ``robots/birthsim.toml`` must reproduce to 1e-12
(issue 24, section 4: "Record today's values as the test reference before the switch").
``tests/test_robot_reference.py`` evaluates the current library at the stored inputs and compares.

Record again (after a deliberate change of a generated function, e.g. a controller's law) with one
command, from the repository's root, on a library built from the sources (``make codegen``)::

    .venv/bin/python tests/data/robot_reference.py --record

(``--check`` compares without writing: what the test does.)  The file records the library's content
hash and the commit it was recorded at, so a reference is always traceable to its sources.

The points (:data:`N_POINTS` per function, seed :data:`SEED`): every input named by the function's
manifest entry is drawn element by element from the layout tables of ``models/layout.py``, by the
element's name and unit, inside the model's domain (:func:`element_range`): piston positions inside
95 % of the stroke (``l_i / 2`` of the parameter table), chamber pressures in [P_atm, P_s] (P_s of the
valve-map synthesis, NOTES 1), temperatures 273-330 K, velocities within 0.5 m/s, flows within the
valve's 3 g/s, voltages 0-10 V, forces within 60 N, gains and stiffnesses positive.  Inputs of the
same name and layout share their draws between functions (``q`` is one set of positions for all),
which keeps the file small; ``pos`` and the Cartesian jet's position are the forward kinematics of
drawn positions (inside the workspace).  The parameter vector is the table's defaults (``nominal``),
and each switch of the table flipped alone (``friction_lugre = 1``, ``ctl_full_obs = 0``,
``ctl_bs_obs = 1``) for the functions whose outputs it changes; the valve map is the default map file
(its SHA-256 recorded).  Every output is finite at every point (a point that gives a non-finite output
is drawn again; the count is recorded).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
OUT = HERE / "robot_reference.npz"
SEED = 24
N_POINTS = 300
COMMAND = ".venv/bin/python tests/data/robot_reference.py --record"
# the tolerance of the comparison: |new - ref| <= RTOL |ref| + ATOL_RANGE max_k |ref_k| for each output
# element over the points (relative, plus absolute relative to that element's range: an element that is
# zero at one point by cancellation is judged on its scale, not on 0)
RTOL = 1e-12
ATOL_RANGE = 1e-12


def element_range(name: str, unit: str, P: dict) -> tuple[float, float]:
    """The interval one input element is drawn from, by its layout name and unit (the domain of the models)."""
    half = {"1": 0.95 * P["l1"] / 2, "2": 0.95 * P["l2"] / 2}
    if unit == "m" and name.startswith(("y", "y_d")):                    # pistons: inside the stroke
        h = half[name[-1]]
        return -h, h
    if unit == "m" and name.startswith("zb"):                             # LuGre bristles: within F_c / sigma0
        z = P["F_c" + name[-1]] / P["sigma0"]
        return -z, z
    if unit == "Pa":
        return P["P_atm"], P["P_s"]
    if unit == "K":
        return 273.0, 330.0
    table = {"m/s": (-0.5, 0.5), "m/s^2": (-3.0, 3.0), "m/s^3": (-30.0, 30.0), "kg/s": (-3e-3, 3e-3),
             "V": (0.0, 10.0), "N": (-60.0, 60.0), "N*s": (-1.0, 1.0), "N/(m*s)": (-2e4, 2e4),
             "N*s/m": (20.0, 200.0)}
    if unit == "N/m":
        if name == "K_clxy":                      # the off-diagonal stiffness: K stays positive definite
            return -300.0, 300.0
        return (3e3, 3e4) if name.startswith(("K_pneu", "F_pneu")) else (500.0, 4000.0)
    if unit in table:
        return table[unit]
    raise KeyError(f"no domain for input element {name!r} [{unit}]: add it to element_range")


def _layouts():
    from birthsim_models import layout as L
    return L


def input_kind(fn: str, name: str, shape) -> tuple[str, object]:
    """(kind, how to draw it) of input ``name`` of function ``fn``: a layout, or a special rule."""
    L = _layouts()
    n = shape[0] * shape[1]
    by_name = {"x": L.STATE, "meas": L.MEAS, "ref": L.REF, "sched": L.SCHED, "F_cart": L.FORCE, "F_hat": L.F_HAT,
               "U": L.VOLTAGES, "q_m": L.FLOWS, "u": L.CM_INPUT, "q_AT": L.CM_INPUT, "q_req": L.QREQ,
               "q_sat": L.QSAT}
    if name == "X":
        return ("X_full", L.CMF_STATE) if fn.startswith("full_") else ("X", L.CM_STATE)
    if name == "xi":
        return ("xi", L.XI) if n == L.XI.size else (f"xi_{n}", ("slice", L.XI, n))
    if name in by_name:
        assert by_name[name].size == n, (fn, name, n)
        return name, by_name[name]
    special = {"q": ("q", ("pistons",)), "qdot": ("qdot", ("uniform", -0.5, 0.5)),
               "zb": ("zb", ("bristles",)), "P": ("P", ("pressures",)), "sgn": ("sgn", ("signs",)),
               "C": ("C", ("uniform", 20.0, 400.0)), "K_cart": ("K_cart", ("uniform", 500.0, 4000.0)),
               "B_cl": ("B_cl", ("uniform", 20.0, 200.0)), "K_clxy": ("K_clxy", ("uniform", -300.0, 300.0)),
               "v_sgn": ("v_sgn", ("uniform", 1e-3, 5e-3)), "pos": ("pos", ("fkm",)),
               "pos_jet": ("pos_jet", ("jet",)), "K_pneud": ("K_pneud", ("uniform", 1e3, 8e3)),
               # the anti-windup stage: the law's integrator rates and the requested flows' sensitivity to them
               "xi_rate": ("xi_rate", ("uniform", -1e4, 1e4)), "dq_dxi": ("dq_dxi", ("uniform", -1e-6, 1e-6))}
    if name == "h":
        # a plant sub-step of the explicit steps, a control period of the linearly implicit ones
        return ("h_imex", ("uniform", 1e-4, 1e-3)) if "imex" in fn else ("h", ("uniform", 1e-5, 2e-4))
    if name in special:
        return special[name]
    raise KeyError(f"{fn}: no rule to draw input {name!r} {tuple(shape)}: add it to input_kind")


def draw(kind_rule, n: int, P: dict, rng, lib, p, m: int = 1) -> np.ndarray:
    """``n`` draws of one input kind of ``m`` entries (rows)."""
    L = _layouts()
    if isinstance(kind_rule, L.Layout):
        lo_hi = [element_range(e, kind_rule.unit(e), P) for e in kind_rule.names]
        lo, hi = np.array(lo_hi).T
        return lo + (hi - lo) * rng.random((n, kind_rule.size))
    tag = kind_rule[0]
    if tag == "slice":
        _, layout, m = kind_rule
        return draw(layout, n, P, rng, lib, p)[:, :m]
    if tag == "uniform":
        return kind_rule[1] + (kind_rule[2] - kind_rule[1]) * rng.random((n, m))
    if tag == "pistons":
        h = 0.95 * np.array([P["l1"], P["l2"]]) / 2
        return h * (2 * rng.random((n, 2)) - 1)
    if tag == "bristles":
        z = np.array([P["F_c1"], P["F_c2"]]) / P["sigma0"]
        return z * (2 * rng.random((n, 2)) - 1)
    if tag == "pressures":
        return P["P_atm"] + (P["P_s"] - P["P_atm"]) * rng.random((n, 4))
    if tag == "signs":
        return np.where(rng.random((n, 2)) < 0.5, -1.0, 1.0)
    if tag == "fkm":
        return lib.fkm.batch(q=draw(("pistons",), n, P, rng, lib, p), p=p)
    if tag == "jet":
        jet = np.empty((n, 2, 4))
        jet[:, :, 0] = draw(("fkm",), n, P, rng, lib, p)
        for k, a in ((1, 0.3), (2, 3.0), (3, 30.0)):
            jet[:, :, k] = a * (2 * rng.random((n, 2)) - 1)
        return jet
    raise KeyError(tag)


def variants():
    """name -> parameter overrides: the defaults, and each switch of the table flipped alone."""
    from birthsim_models import params
    out = {"nominal": {}}
    for q in params.PARAMS:
        if q.choices:
            other = [c for c in q.choices if c != q.default]
            out[f"{q.name}={other[0]:g}"] = {q.name: other[0]}
    return out


def _as_rows(a: np.ndarray, n: int) -> np.ndarray:
    return np.asarray(a, float).reshape(n, -1)


def evaluate(lib, fn: str, inputs: dict, p, vmap) -> dict:
    """Outputs of ``fn`` at rows of ``inputs`` (name -> array with a leading axis): name -> (n, size)."""
    f = getattr(lib, fn)
    n = next(iter(inputs.values())).shape[0]
    shapes = dict(f.inputs)
    kwargs = {name: np.asarray(a, float).reshape((n,) if shapes[name] == (1, 1) else
                                                 (n, shapes[name][0]) if shapes[name][1] == 1 else (n, *shapes[name]))
              for name, a in inputs.items()}
    kwargs["p"] = p
    if any(name == "valve_map" for name, _ in f.inputs):
        kwargs["valve_map"] = vmap
    out = f.batch(**kwargs)
    names = [o for o, _ in f.outputs]
    if len(names) == 1:
        return {names[0]: _as_rows(out, n)}
    return {k: _as_rows(out[k], n) for k in names}


def record(n: int = N_POINTS, seed: int = SEED) -> dict:
    """The arrays of the reference file (name -> array), ``meta`` a JSON string."""
    import birthsim
    from birthsim import valve_maps
    from birthsim_models import params
    lib = birthsim.load()
    vmap = valve_maps.default()
    P = {**params.as_dict(params.defaults()), **{q.name: q.default for q in params.VALVE_SYNTH}}
    rng = np.random.default_rng(seed)
    pv = {name: params.pack(ov) for name, ov in variants().items()}
    kinds, arrays, meta_fn, redrawn = {}, {}, {}, {}
    for entry in lib.manifest["functions"]:
        fn = entry["name"]
        sizes = {i["name"]: i["shape"][0] * i["shape"][1] for i in entry["inputs"]}
        names = {i["name"]: input_kind(fn, i["name"], i["shape"])
                 for i in entry["inputs"] if i["name"] not in ("p", "valve_map")}
        for name, (kind, rule) in names.items():
            if kind not in kinds:
                kinds[kind] = draw(rule, n, P, rng, lib, pv["nominal"], sizes[name])
        rows = {name: kinds[kind] for name, (kind, _) in names.items()}
        outs = {v: evaluate(lib, fn, rows, pv[v], vmap) for v in pv}
        bad = np.zeros(n, bool)
        for o in outs.values():
            for a in o.values():
                bad |= ~np.all(np.isfinite(a), axis=1)
        if bad.any():                                  # draw those points again, for this function alone
            redrawn[fn] = int(bad.sum())
            rows = {name: a.copy() for name, a in rows.items()}
            for name, (_kind, rule) in names.items():
                rows[name][bad] = draw(rule, int(bad.sum()), P, rng, lib, pv["nominal"], sizes[name])
                arrays[f"in/{fn}/{name}"] = rows[name]
            outs = {v: evaluate(lib, fn, rows, pv[v], vmap) for v in pv}
            for o in outs.values():
                for k, a in o.items():
                    if not np.all(np.isfinite(a)):
                        raise RuntimeError(f"{fn}: output {k} not finite after drawing {redrawn[fn]} points again")
        kept = ["nominal"] + [v for v in pv if v != "nominal"
                              and any(not np.array_equal(outs[v][k], outs["nominal"][k]) for k in outs[v])]
        for v in kept:
            for k, a in outs[v].items():
                arrays[f"out/{fn}/{v}/{k}"] = a
        meta_fn[fn] = {"inputs": {name: kind for name, (kind, _) in names.items()},
                       "own_inputs": [name for name in names if f"in/{fn}/{name}" in arrays],
                       "outputs": [o["name"] for o in entry["outputs"]], "variants": kept}
    for kind, a in kinds.items():
        arrays[f"in/{kind}"] = a
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                cwd=HERE, timeout=30).stdout.strip()
    except OSError:
        commit = ""
    meta = {"seed": seed, "points": n, "content_hash": lib.manifest["content_hash"], "commit": commit,
            "valve_map": vmap.name, "valve_map_sha256": vmap.sha256, "param_names": list(params.NAMES),
            "variants": {v: variants()[v] for v in pv}, "redrawn": redrawn, "functions": meta_fn,
            "rtol": RTOL, "atol_range": ATOL_RANGE, "command": COMMAND}
    arrays["meta"] = np.array(json.dumps(meta, sort_keys=True))
    return arrays


def load(path: Path = OUT) -> tuple[dict, dict]:
    """(meta, arrays) of a reference file."""
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    return json.loads(str(arrays.pop("meta"))), arrays


def compare(lib, meta: dict, arrays: dict, vmap) -> list[str]:
    """One line per function output (and variant) that the library does not reproduce, or per mismatch of
    the recorded set-up (parameters, map, functions); empty when every value is within tolerance."""
    from birthsim_models import params
    problems = []
    gone = [n for n in meta["param_names"] if n not in params.INDEX]
    if gone:
        return [f"parameters {gone} of the reference are not in the table: re-record ({meta['command']})"]
    if vmap.sha256 != meta["valve_map_sha256"]:
        problems.append(f"the default valve map is not the recorded one ({meta['valve_map']}): re-record")
    have = set(lib.functions)
    for fn, m in meta["functions"].items():
        if fn not in have:
            problems.append(f"{fn}: in the reference, not in the library")
            continue
        rows = {name: arrays[f"in/{fn}/{name}"] if name in m["own_inputs"] else arrays[f"in/{kind}"]
                for name, kind in m["inputs"].items()}
        for v in m["variants"]:
            p = params.pack(meta["variants"][v])
            try:
                outs = evaluate(lib, fn, rows, p, vmap)
            except (TypeError, ValueError) as exc:
                problems.append(f"{fn} [{v}]: cannot be evaluated at the recorded inputs: {exc}")
                break
            for k in m["outputs"]:
                ref, new = arrays[f"out/{fn}/{v}/{k}"], outs.get(k)
                if new is None or new.shape != ref.shape:
                    problems.append(f"{fn} [{v}]: output {k} shape {None if new is None else new.shape}, "
                                    f"recorded {ref.shape}")
                    continue
                tol = RTOL * np.abs(ref) + ATOL_RANGE * np.abs(ref).max(axis=0)
                d = np.abs(new - ref)
                if not np.all(d <= tol):
                    i, j = np.unravel_index(np.argmax(d - tol), d.shape)
                    problems.append(f"{fn} [{v}]: output {k}[{j}] differs at {int(np.sum(d > tol))} of "
                                    f"{d.size} values, the largest at point {i}: {new[i, j]!r} against the "
                                    f"recorded {ref[i, j]!r} (|d| = {d[i, j]:.3g} > {tol[i, j]:.3g})")
    extra = sorted(have - set(meta["functions"]))
    if extra:
        problems.append(f"functions {extra} of the library are not in the reference: re-record ({meta['command']})")
    return problems


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--record", action="store_true", help=f"evaluate the library and write {OUT.name}")
    g.add_argument("--check", action="store_true", help=f"compare the library with {OUT.name}")
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    if a.record:
        arrays = record()
        np.savez_compressed(a.out, **arrays)
        meta = json.loads(str(arrays["meta"]))
        n_values = sum(v.size for k, v in arrays.items() if k != "meta")
        print(f"{a.out}: {len(meta['functions'])} functions, {meta['points']} points each, {n_values} values, "
              f"{a.out.stat().st_size} bytes; library {meta['content_hash']}, redrawn {meta['redrawn'] or 'none'}")
        return 0
    import birthsim
    from birthsim import valve_maps
    meta, arrays = load(a.out)
    problems = compare(birthsim.load(), meta, arrays, valve_maps.default())
    print("\n".join(problems) if problems else f"{a.out.name}: every function equal (rtol {RTOL}, "
                                                f"atol {ATOL_RANGE} of each output's range)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
