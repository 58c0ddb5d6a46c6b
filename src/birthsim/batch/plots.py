"""A sweep's figures (PNG), from its rows.

- ``stiffness_errors.png``: the Table 4 errors (eq. B.1) of every run, one panel per
  plateau kind and axis (x-only, y-only, both: x, both: y), one box per controller and
  setting (K_set, B_cl1/B_cl2);
- ``summary_hist.png``: histograms per controller of the largest single-axis and
  two-axis errors of each run;
- ``sensitivity.png`` (when plant parameters vary): each run's largest single-axis error
  against each varied plant parameter, per controller;
- ``tracking_hist.png`` instead, for a scenario without disturbance plateaus: histograms
  of the rms tracking errors.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from birthsim_models import controller_table

COLORS = {c.name: c.color for c in controller_table.CONTROLLERS}   # the controller table's colours
BOX_MIN = 5          # fewer runs per setting and controller than this: points instead of a box
PANELS = (("x", "x", "x-only plateaus: error on x"), ("y", "y", "y-only plateaus: error on y"),
          ("xy", "x", "two-axis plateaus: error on x"), ("xy", "y", "two-axis plateaus: error on y"))


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _ok(rows):
    return [r for r in rows if r.get("status") == "ok"]


def stiffness_errors(rows: list[dict], path: Path, title: str) -> None:
    plt = _plt()
    rows = _ok(rows)
    ctls = sorted({r["controller"] for r in rows})
    fig, axes = plt.subplots(2, 2, figsize=(13, 8), squeeze=False)
    for ax, (direction, axis, name) in zip(axes.flat, PANELS, strict=True):
        data = {}                                           # (K_set, B1, B2) -> controller -> errors
        for r in rows:
            for e in r.get("stiffness", []):
                v = e.get(f"err_{axis}_pct")
                if e["direction"] != direction or v is None:
                    continue
                g = (e[f"K_set_{axis}"], e["B_cl1"], e["B_cl2"])
                data.setdefault(g, {}).setdefault(r["controller"], []).append(v)
        groups = sorted(data)
        width = 0.8 / max(len(ctls), 1)
        for j, c in enumerate(ctls):
            pos = [i + (j - (len(ctls) - 1) / 2) * width for i, g in enumerate(groups) if c in data[g]]
            vals = [data[g][c] for g in groups if c in data[g]]
            if not vals:
                continue
            color = COLORS.get(c, "0.6")
            few = [(p, v) for p, v in zip(pos, vals, strict=True) if len(v) < BOX_MIN]
            many = [(p, v) for p, v in zip(pos, vals, strict=True) if len(v) >= BOX_MIN]
            if many:                                        # a distribution: a box
                bp = ax.boxplot([v for _, v in many], positions=[p for p, _ in many], widths=width * 0.85,
                                patch_artist=True, manage_ticks=False, flierprops={"markersize": 3},
                                medianprops={"color": "k"})
                for b in bp["boxes"]:
                    b.set_facecolor(color)
                    b.set_alpha(0.55)
            for p, v in few:                                # a few runs (a grid): the points
                ax.plot([p] * len(v), v, "o", color=color, ms=4)
            ax.plot([], [], "s", color=color, alpha=0.55, label=c)
        ax.set_xticks(range(len(groups)))
        ax.set_xticklabels([f"K={k:g}\nB={b1:g}/{b2:g}" for k, b1, b2 in groups], fontsize=7,
                           rotation=90 if len(groups) > 6 else 0)
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_title(name, fontsize=10)
        ax.set_ylabel("(K_meas - K_set) / K_set [%]")
        ax.grid(alpha=0.3, axis="y")
        if groups:
            ax.legend(fontsize=8)
    fig.suptitle(f"{title}: closed-loop stiffness errors (eq. B.1, Table 4), {len(rows)} runs")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


STIFFNESS_HIST = (("summary", "max_abs_err_single_axis", "largest |error| over single-axis plateaus [%]"),
                  ("summary", "max_abs_err_xy", "largest |error| over two-axis plateaus [%]"))
TRACKING_HIST = (("tracking", "tracking_rms_x_mm", "rms x_c - x_cd after settling [mm]"),
                 ("tracking", "tracking_rms_y_mm", "rms y_c - y_cd after settling [mm]"))


def summary_hist(rows: list[dict], path: Path, title: str, panels=STIFFNESS_HIST,
                 what="largest stiffness error of each run") -> None:
    plt = _plt()
    rows = _ok(rows)
    ctls = sorted({r["controller"] for r in rows})
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 4.5), squeeze=False)
    for ax, (src, key, name) in zip(axes.flat, panels, strict=True):
        vals = {c: [r[src][key] for r in rows if r["controller"] == c and r[src].get(key) is not None]
                for c in ctls}
        allv = [v for vs in vals.values() for v in vs]
        if not allv:
            continue
        bins = np.histogram_bin_edges(allv, bins=min(30, max(5, len(allv) // 4)))
        for c, vs in vals.items():
            ax.hist(vs, bins=bins, alpha=0.55, color=COLORS.get(c, "0.6"),
                    label=f"{c} (median {np.median(vs):.2f} %)" if vs else c)
        ax.set_xlabel(name)
        ax.set_ylabel("runs")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{title}: {what}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def sensitivity(rows: list[dict], names: list[str], path: Path, title: str) -> None:
    plt = _plt()
    rows = _ok(rows)
    ctls = sorted({r["controller"] for r in rows})
    n = len(names)
    cols = min(n, 4)
    fig, axes = plt.subplots((n + cols - 1) // cols, cols, figsize=(3.6 * cols, 3.2 * ((n + cols - 1) // cols)),
                             squeeze=False)
    for ax, name in zip(axes.flat, names, strict=True):
        for c in ctls:
            pts = [(r["plant"][name], r["summary"]["max_abs_err_single_axis"]) for r in rows
                   if r["controller"] == c and r["summary"].get("max_abs_err_single_axis") is not None]
            if pts:
                x, y = np.array(pts).T
                ax.scatter(x, y, s=8, alpha=0.6, color=COLORS.get(c, "0.6"), label=c)
        ax.set_xlabel(name)
        ax.set_ylabel("max |err| single axis [%]", fontsize=8)
        ax.grid(alpha=0.3)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-3, 4))
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"{title}: largest single-axis stiffness error against the plant parameters")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def by_level(stats: list[dict], axes: list, controllers: list, path: Path, title: str) -> Path:
    """``by_level.png``: per axis, the bias (mean signed error) and the worst |error| of the single-axis
    stiffness (eq. B.1, %), and the rms tracking error (mm) where runs track, at each level, per controller."""
    plt = _plt()
    has_track = any(r.get("tracking_rms_x_mm") is not None for r in stats)
    nrow = 3 if has_track else 2
    fig, axs = plt.subplots(nrow, len(axes), figsize=(max(5.0, 4.2 * len(axes)), 2.8 * nrow), squeeze=False)
    rows_def = [("mean_err_single_axis", "stiffness bias [%]"),
                ("max_abs_err_single_axis", "worst |stiffness error| [%]")]
    if has_track:
        rows_def.append(("tracking_rms_x_mm", "rms tracking error x [mm]"))
    for j, (axis, levels) in enumerate(axes):
        x = np.arange(len(levels))
        for i, (key, ylabel) in enumerate(rows_def):
            ax = axs[i, j]
            for k, c in enumerate(controllers):
                entry = controller_table.lookup(c)
                y = [next((r[key] for r in stats if r["axis"] == axis and r["level"] == lv and r["controller"] == c),
                          None) for lv in levels]
                y = np.array([np.nan if v is None else v for v in y], float)
                ax.plot(x + 0.08 * (k - 1), y, marker="o", ms=4, color=entry.color, linestyle=entry.linestyle,
                        label=entry.display)
            if key == "mean_err_single_axis":
                ax.axhline(0.0, color="0.6", lw=0.8)
            ax.set_ylabel(ylabel, fontsize=8)
            ax.set_xticks(x)
            ax.set_xticklabels([str(lv) for lv in levels], rotation=40, ha="right", fontsize=7)
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_title(f"against {axis}", fontsize=9)
    handles, labels = axs[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=len(controllers), fontsize=8, bbox_to_anchor=(0.5, 1.0))
    fig.suptitle(f"{title}: stiffness and tracking against each axis", y=1.04, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def write_all(rows: list[dict], varied_plant: list[str], folder: Path, title: str) -> list[Path]:
    """Every figure that the rows support; returns the files written."""
    folder = Path(folder)
    out = []
    if not _ok(rows):
        return out
    if any(r.get("stiffness") for r in _ok(rows)):
        stiffness_errors(rows, folder / "stiffness_errors.png", title)
        summary_hist(rows, folder / "summary_hist.png", title)
        out += [folder / "stiffness_errors.png", folder / "summary_hist.png"]
        if varied_plant:
            sensitivity(rows, varied_plant, folder / "sensitivity.png", title)
            out.append(folder / "sensitivity.png")
    else:                                   # no disturbance plateaus: the tracking errors
        summary_hist(rows, folder / "tracking_hist.png", title, TRACKING_HIST, "tracking errors of each run")
        out.append(folder / "tracking_hist.png")
    return out
