"""A sweep's figures, from its rows (``--format png|svg|pdf``).

- ``stiffness_errors``: the Table 4 errors (eq. B.1) of every run, one panel per plateau
  kind and axis (x-only, y-only, both: x, both: y), per controller and plateau setting
  (K_set, B_cl1/B_cl2).  A box summarises only runs that differ by their random plant
  draws alone (one grid point); runs of several grid points are drawn as points, one per
  run, never pooled into a box (their grid axes are read in ``by_level`` and ``grid_map``);
- ``summary_hist``: per controller, step histograms (outlines in the controller's colour and
  line style, so they never hide each other) of the largest single-axis and two-axis
  errors of each run; ``tracking_hist`` instead for a scenario without plateaus;
- ``sensitivity`` (when plant parameters vary): each run's largest single-axis error
  against each varied plant parameter, per controller, with the median per bin (drawn
  parameters) or per level (a plant grid) as a line.  With other grid axes the error is
  read from the median of the run's grid point (same controller), so that a grid axis's
  effect is not taken for the parameter's;
- ``by_level``: per grid axis, the bias and the worst |error| (and the rms tracking
  errors) at each level, per controller, as lines;
- ``grid_map`` (a sweep of two grid axes, e.g. K_cl x B_cl): per controller, a heatmap of
  the worst single-axis |error| at each grid point.

Every axis carries its unit (a grid axis the unit of the settings it sets, from the
scenario schema or the parameter table; a labelled axis of settings of several units is
shown by its levels); every legend sits outside the panels.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from birthsim_models import controller_table

from ..paper_report import DPI, check_format

COLORS = {c.name: c.color for c in controller_table.CONTROLLERS}   # the controller table's colours
MARKERS = dict(zip(controller_table.NAMES, "os^Dv<>p", strict=False))   # points: a marker per controller
BOX_MIN = 5          # fewer runs per setting and controller than this: points instead of a box
BINS = 8             # sensitivity: the median line over this many quantile bins of a drawn parameter
JITTER = 0.25        # points: spread over this fraction of a box's width, so runs at one value stay apart
SEED_JITTER = 0      # the jitter's seed: a figure is reproducible from its rows
TICKS_FLAT = 12      # more plateau settings than this: their tick labels turned upright
PANELS = (("x", "x", "x-only plateaus: error on x"), ("y", "y", "y-only plateaus: error on y"),
          ("xy", "x", "two-axis plateaus: error on x"), ("xy", "y", "two-axis plateaus: error on y"))
ERR_LABEL = "(K_meas - K_set) / K_set [%]"
WORST = "max_abs_err_single_axis"


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _ok(rows):
    return [r for r in rows if r.get("status") == "ok"]


def _style(c: str) -> dict:
    e = controller_table.lookup(c)
    return {"color": e.color, "ls": e.linestyle, "label": e.display}


def _save(fig, path: Path, close: bool = True):
    """Write ``fig`` in the format of ``path``'s suffix; the path, or the open figure when not ``close``."""
    path = Path(path)
    check_format(path.suffix.lstrip("."))
    fig.savefig(path, dpi=DPI)
    if not close:
        return fig
    _plt().close(fig)
    return path


def _fig_legend(fig, axes) -> None:
    """One legend below the panels (outside every data area): each label of ``axes`` once."""
    seen = {}
    for a in axes:
        for h, lab in zip(*a.get_legend_handles_labels(), strict=True):
            if not lab.startswith("_"):
                seen.setdefault(lab, h)
    if seen:
        fig.legend(list(seen.values()), list(seen), loc="outside lower center", ncol=min(len(seen), 4), fontsize=8,
                   frameon=False)


def _cell(row, grid, skip=()) -> tuple:
    """The grid point of a run: its level on every grid axis (but ``skip``)."""
    vals = {**row.get("plant", {}), **row.get("levels", {})}
    return tuple(str(vals.get(name)) for name, _ in grid if name not in skip)


def axis_units(spec) -> dict:
    """{grid axis name: unit} of a sweep's grid axes: the unit the settings it sets share, "" when they have none
    or several (a labelled case axis) -- such an axis is shown by its levels."""
    from birthsim_models import params as _params
    from .. import scenario as scenario_mod
    by_key = {}
    for e in scenario_mod.describe():
        by_key.setdefault(e.key, e.unit)
    out = {"scenario": ""}
    for a in spec.axes:
        units = set()
        for k in a.keys:
            name = k.split(".", 1)[1] if k.startswith(("params.", "ctl_params.")) else None
            if a.plant:
                units.add(_params.BY_NAME[k].unit)
            elif name is not None:
                units.add(_params.BY_NAME[name].unit)
            else:
                units.add(by_key.get(k if "." in k else f"scenario.{k}", ""))
        u = units.pop() if len(units) == 1 else ""
        out[a.name] = "" if u in ("-", "") or u.startswith("(") else u
    return out


def axis_label(name: str, units: dict | None) -> str:
    """``K_cl [N/m]``; ``case (level)`` for an axis without a unit."""
    u = (units or {}).get(name, "")
    return f"{name} [{u}]" if u else f"{name} (level)"


def _param_unit(name: str) -> str:
    from birthsim_models import params as _params
    p = _params.BY_NAME.get(name)
    return p.unit if p is not None and p.unit not in ("", "-") else "-"


# --------------------------------------------------------------------------- stiffness errors

def stiffness_errors(rows: list[dict], path: Path, title: str, grid=(), close: bool = True):
    plt = _plt()
    rows = _ok(rows)
    ctls = [c for c in controller_table.NAMES if any(r["controller"] == c for r in rows)]
    fig, axes = plt.subplots(2, 2, figsize=(13, 8.5), squeeze=False, layout="constrained")
    rng = np.random.default_rng(SEED_JITTER)
    pooled = False
    for ax, (direction, axis, name) in zip(axes.flat, PANELS, strict=True):
        data = {}                                 # (K_set, B1, B2) -> controller -> [(grid point, error)]
        for r in rows:
            for e in r.get("stiffness", []):
                v = e.get(f"err_{axis}_pct")
                if e["direction"] != direction or v is None:
                    continue
                g = (e[f"K_set_{axis}"], e["B_cl1"], e["B_cl2"])
                data.setdefault(g, {}).setdefault(r["controller"], []).append((_cell(r, grid), v))
        groups = sorted(data)
        width = 0.8 / max(len(ctls), 1)
        for j, c in enumerate(ctls):
            st = _style(c)
            for i, g in enumerate(groups):
                pts = data[g].get(c, [])
                if not pts:
                    continue
                pos = i + (j - (len(ctls) - 1) / 2) * width
                vals = [v for _, v in pts]
                one_point = len({cell for cell, _ in pts}) == 1
                if one_point and len(vals) >= BOX_MIN:        # random draws at one grid point: a distribution
                    bp = ax.boxplot([vals], positions=[pos], widths=width * 0.85, patch_artist=True,
                                    manage_ticks=False, flierprops={"markersize": 3}, medianprops={"color": "k"})
                    for b in bp["boxes"]:
                        b.set_facecolor(st["color"])
                        b.set_alpha(0.5)
                        b.set_linestyle(st["ls"])
                else:                                          # a few runs, or several grid points: each run
                    pooled |= not one_point
                    x = pos + (rng.random(len(vals)) - 0.5) * width * JITTER * 2
                    ax.plot(x, vals, MARKERS[c], color=st["color"], ms=3.5, alpha=0.8, ls="none")
            ax.plot([], [], MARKERS[c], color=st["color"], ls=st["ls"], label=st["label"])
        ax.set_xticks(range(len(groups)))
        ax.set_xticklabels([f"{k:g}\n{b1:g}/{b2:g}" for k, b1, b2 in groups], fontsize=7,
                           rotation=90 if len(groups) > TICKS_FLAT else 0)
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("plateau setting: K_set [N/m] over B_cl1/B_cl2 [N s/m]", fontsize=8)
        ax.set_ylabel(ERR_LABEL, fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    _fig_legend(fig, axes.flat)
    note = ("; boxes only over random draws at one grid point, points: one run each" if pooled else "")
    fig.suptitle(f"{title}: closed-loop stiffness errors (eq. B.1, Table 4), {len(rows)} runs{note}", fontsize=10)
    return _save(fig, path, close)


# --------------------------------------------------------------------------- histograms

STIFFNESS_HIST = (("summary", "max_abs_err_single_axis", "largest |error| over single-axis plateaus [%]"),
                  ("summary", "max_abs_err_xy", "largest |error| over two-axis plateaus [%]"))
TRACKING_HIST = (("tracking", "tracking_rms_x_mm", "rms x_c - x_cd after settling [mm]"),
                 ("tracking", "tracking_rms_y_mm", "rms y_c - y_cd after settling [mm]"))
HIST_BINS = 30       # at most; fewer for few runs (a quarter of them, at least 5)


def summary_hist(rows: list[dict], path: Path, title: str, panels=STIFFNESS_HIST,
                 what="largest stiffness error of each run", grid=(), close: bool = True):
    plt = _plt()
    rows = _ok(rows)
    ctls = [c for c in controller_table.NAMES if any(r["controller"] == c for r in rows)]
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 4.8), squeeze=False, layout="constrained")
    for ax, (src, key, name) in zip(axes.flat, panels, strict=True):
        vals = {c: [r[src][key] for r in rows if r["controller"] == c and r[src].get(key) is not None]
                for c in ctls}
        allv = [v for vs in vals.values() for v in vs]
        if allv:
            bins = np.histogram_bin_edges(allv, bins=min(HIST_BINS, max(5, len(allv) // 4)))
            for c, vs in vals.items():
                st = _style(c)
                if vs:
                    ax.hist(vs, bins=bins, histtype="step", lw=1.6, color=st["color"], ls=st["ls"],
                            label=f"{st['label']} (median {np.median(vs):.3g})")
        ax.set_xlabel(name, fontsize=8)
        ax.set_ylabel("runs [count]", fontsize=8)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.01), fontsize=7, frameon=False, ncol=1)
    cells = len({_cell(r, grid) for r in rows}) if grid else 1
    note = f" (over {cells} grid points: by_level reads each grid axis)" if cells > 1 else ""
    fig.suptitle(f"{title}: {what}{note}", fontsize=10)
    return _save(fig, path, close)


# --------------------------------------------------------------------------- sensitivity

def sensitivity(rows: list[dict], names: list[str], path: Path, title: str, grid=(), close: bool = True):
    plt = _plt()
    rows = [r for r in _ok(rows) if r["summary"].get(WORST) is not None]
    ctls = [c for c in controller_table.NAMES if any(r["controller"] == c for r in rows)]
    grid_names = {n for n, _ in grid}
    n = len(names)
    cols = min(n, 4)
    nrow = (n + cols - 1) // cols
    fig, axes = plt.subplots(nrow, cols, figsize=(3.9 * cols, 3.4 * nrow + 0.8), squeeze=False, layout="constrained")
    centred_any = False
    for ax, name in zip(axes.flat, names, strict=False):
        others = [g for g in grid if g[0] != name]
        centred = bool(others)
        centred_any |= centred
        for c in ctls:
            st = _style(c)
            mine = [r for r in rows if r["controller"] == c]
            med = {}
            if centred:                       # the median of each grid point (the other grid axes)
                for cell in {_cell(r, others) for r in mine}:
                    med[cell] = float(np.median([r["summary"][WORST] for r in mine if _cell(r, others) == cell]))
            x = np.array([float(r["plant"][name]) for r in mine])
            y = np.array([r["summary"][WORST] - (med[_cell(r, others)] if centred else 0.0) for r in mine])
            if not x.size:
                continue
            ax.plot(x, y, MARKERS[c], color=st["color"], ms=3, alpha=0.45, ls="none")
            if name in grid_names:            # a plant grid: the median at each level
                lv = np.unique(x)
                line = [np.median(y[x == v]) for v in lv]
            else:                             # drawn: the median in each quantile bin
                edges = np.unique(np.quantile(x, np.linspace(0, 1, BINS + 1)))
                idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
                lv = [float(np.median(x[idx == k])) for k in range(len(edges) - 1) if np.any(idx == k)]
                line = [float(np.median(y[idx == k])) for k in range(len(edges) - 1) if np.any(idx == k)]
            ax.plot(lv, line, color=st["color"], ls=st["ls"], lw=1.5, label=st["label"])
        ax.set_xlabel(f"{name} [{_param_unit(name)}] (plant)", fontsize=8)
        ax.set_ylabel(("worst |err| - median at its grid point [%]" if centred else "worst |err| single axis [%]"),
                      fontsize=8)
        ax.grid(alpha=0.3)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4))
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    _fig_legend(fig, axes.flat[:n])
    how = (" (each run against the median of its grid point: the grid axes' effects are in by_level)"
           if centred_any else "")
    fig.suptitle(f"{title}: largest single-axis stiffness error against the plant parameters{how}", fontsize=10)
    return _save(fig, path, close)


# --------------------------------------------------------------------------- grid axes

def by_level(stats: list[dict], axes: list, controllers: list, path: Path, title: str, units=None,
             close: bool = True):
    """``by_level``: per axis, the bias (mean signed error) and the worst |error| of the single-axis
    stiffness (eq. B.1, %), and the rms tracking error (mm) where runs track, at each level, per controller."""
    plt = _plt()
    has_track = any(r.get("tracking_rms_x_mm") is not None for r in stats)
    rows_def = [("mean_err_single_axis", "stiffness bias [%]"),
                ("max_abs_err_single_axis", "worst |stiffness error| [%]")]
    if has_track:
        rows_def += [("tracking_rms_x_mm", "rms tracking error x [mm]"),
                     ("tracking_rms_y_mm", "rms tracking error y [mm]")]
    nrow = len(rows_def)
    fig, axs = plt.subplots(nrow, len(axes), figsize=(max(5.0, 4.2 * len(axes)), 2.6 * nrow + 0.8), squeeze=False,
                            layout="constrained")
    for j, (axis, levels) in enumerate(axes):
        x = np.arange(len(levels))
        for i, (key, ylabel) in enumerate(rows_def):
            ax = axs[i, j]
            for k, c in enumerate(controllers):
                st = _style(c)
                y = [next((r[key] for r in stats if r["axis"] == axis and r["level"] == lv and r["controller"] == c),
                          None) for lv in levels]
                y = np.array([np.nan if v is None else v for v in y], float)
                ax.plot(x + 0.08 * (k - (len(controllers) - 1) / 2), y, marker=MARKERS[c], ms=4, **st)
            if key == "mean_err_single_axis":
                ax.axhline(0.0, color="0.6", lw=0.8)
            ax.set_ylabel(ylabel, fontsize=8)
            ax.set_xticks(x)
            ax.set_xticklabels([str(lv) for lv in levels], rotation=40, ha="right", fontsize=7)
            ax.set_xlabel(axis_label(axis, units), fontsize=8)
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=7)
            if i == 0:
                ax.set_title(f"against {axis}", fontsize=9)
    _fig_legend(fig, axs[0])
    fig.suptitle(f"{title}: stiffness and tracking against each axis (mean over the runs at each level)", fontsize=10)
    return _save(fig, path, close)


def grid_map(rows: list[dict], axes: list, path: Path, title: str, units=None, key: str = WORST,
             close: bool = True):
    """``grid_map``: for a sweep of exactly two grid axes, per controller a heatmap of ``key`` (the worst
    single-axis |error|, %, the largest over the runs at each grid point); None for other sweeps."""
    if len(axes) != 2:
        return None
    plt = _plt()
    rows = [r for r in _ok(rows) if (r.get("summary") or {}).get(key) is not None]
    ctls = [c for c in controller_table.NAMES if any(r["controller"] == c for r in rows)]
    if not ctls:
        return None
    (ax_a, lv_a), (ax_b, lv_b) = axes
    vals = {}
    for c in ctls:
        m = np.full((len(lv_b), len(lv_a)), np.nan)
        for r in rows:
            if r["controller"] != c:
                continue
            v = {**r.get("plant", {}), **r.get("levels", {})}
            i, j = [str(x) for x in lv_b].index(str(v[ax_b])), [str(x) for x in lv_a].index(str(v[ax_a]))
            m[i, j] = np.nanmax([m[i, j], r["summary"][key]])
        vals[c] = m
    vmax = max(float(np.nanmax(m)) for m in vals.values())
    fig, axs = plt.subplots(1, len(ctls), figsize=(4.6 * len(ctls), 4.2), squeeze=False, layout="constrained")
    for ax, c in zip(axs.flat, ctls, strict=True):
        im = ax.imshow(vals[c], origin="lower", aspect="auto", cmap="viridis", vmin=0.0, vmax=vmax)
        for (i, j), v in np.ndenumerate(vals[c]):
            if np.isfinite(v):
                ax.text(j, i, f"{v:.3g}", ha="center", va="center", fontsize=7,
                        color="w" if v < 0.6 * vmax else "k")
        ax.set_xticks(range(len(lv_a)))
        ax.set_xticklabels([str(x) for x in lv_a], rotation=40, ha="right", fontsize=7)
        ax.set_yticks(range(len(lv_b)))
        ax.set_yticklabels([str(x) for x in lv_b], fontsize=7)
        ax.set_xlabel(axis_label(ax_a, units), fontsize=8)
        ax.set_ylabel(axis_label(ax_b, units), fontsize=8)
        ax.set_title(controller_table.lookup(c).display, fontsize=9)
    fig.colorbar(im, ax=axs.ravel().tolist(), label="worst |stiffness error|, single axis [%]")
    fig.suptitle(f"{title}: worst single-axis stiffness error at each grid point (eq. B.1)", fontsize=10)
    return _save(fig, path, close)


PARALLEL_FIGURES_MIN_ROWS = 100   # rows from which write_all draws in two processes (below: one, no start-up)


def _draw(job) -> Path | None:
    """One figure of :func:`write_all`: ``(function name, args, kwargs)``; its file (None: not drawn)."""
    name, args, kwargs = job
    return globals()[name](*args, **kwargs)


def write_all(rows: list[dict], varied_plant: list[str], folder: Path, title: str, fmt: str = "png", grid=(),
              units=None, parallel: bool | None = None) -> list[Path]:
    """Every figure that the rows support; returns the files written.

    ``grid``: the sweep's grid axes ``[(name, levels)]`` (:func:`birthsim.batch.runner.level_axes`); ``units``:
    their units (:func:`axis_units`).  ``parallel``: draw them in two processes, this one and a
    child (the sensitivity figure, the largest, here; the others there); None: from
    PARALLEL_FIGURES_MIN_ROWS rows on a machine of more than one core.  Matplotlib draws in one
    thread, and its layout engine is most of a figure's time (0.9 s for a 300-run sensitivity
    figure); the child's start-up (about 0.6 s) pays from a few hundred runs.  The files are
    the same either way.
    """
    import os
    check_format(fmt)
    folder = Path(folder)
    if not _ok(rows):
        return []
    if any(r.get("stiffness") for r in _ok(rows)):
        jobs = [("stiffness_errors", (rows, folder / f"stiffness_errors.{fmt}", title, grid), {}),
                ("summary_hist", (rows, folder / f"summary_hist.{fmt}", title), {"grid": grid}),
                ("grid_map", (rows, list(grid), folder / f"grid_map.{fmt}", title, units), {})]
        if varied_plant:
            jobs.insert(2, ("sensitivity", (rows, varied_plant, folder / f"sensitivity.{fmt}", title, grid), {}))
    else:                                   # no disturbance plateaus: the tracking errors
        jobs = [("summary_hist", (rows, folder / f"tracking_hist.{fmt}", title, TRACKING_HIST,
                                  "tracking errors of each run", grid), {})]
    if parallel is None:
        parallel = len(rows) >= PARALLEL_FIGURES_MIN_ROWS and (os.cpu_count() or 1) > 1
    here = [j for j in jobs if j[0] == "sensitivity"] if parallel else jobs
    there = [j for j in jobs if j not in here]
    if not (parallel and here and there):
        return [f for f in map(_draw, jobs) if f is not None]
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as ex:
        pending = ex.submit(_draw_many, there)
        mine = [_draw(j) for j in here]
        theirs = pending.result()
    files = dict(zip([j[0] for j in there], theirs, strict=True)) | dict(zip([j[0] for j in here], mine, strict=True))
    return [f for f in (files[j[0]] for j in jobs) if f is not None]


def _draw_many(jobs) -> list:
    """:func:`_draw` of each job, in a child process of :func:`write_all`."""
    return [_draw(j) for j in jobs]
