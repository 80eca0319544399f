"""A sweep's figures, PNGs beside its table: a metric against one axis (a line per value
of a second axis; a scatter against a Monte Carlo draw), against two axes (a heat map),
or its distribution over the Monte Carlo samples (one histogram per value of an axis).
Points with several runs (samples, replicates) show their mean, with the spread (min to
max) as a band. Only runs with status "ok" count."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..cosim import pyplot, save_figure
from .spec import Figure, Spec

DEFAULT_METRIC = "mean.L2_e"


def default_figures(spec: Spec, metrics: list[str]) -> list[Figure]:
    """What a sweep without [[figures]] draws: the mean tracking error (or the first
    metric) against the first axis (a line per value of the second), or, for a Monte
    Carlo sweep, its distribution (per value of the first axis)."""
    if not metrics:
        return []
    metric = DEFAULT_METRIC if DEFAULT_METRIC in metrics else metrics[0]
    label, scale = ("L2[e] [mm]", 1e3) if metric == DEFAULT_METRIC else (metric, 1.0)
    grid = (["scenario"] if len(spec.scenarios) > 1 else []) + [a.name for a in spec.axes]
    out = []
    if spec.samples:
        out.append(Figure(metric, None, grid[0] if grid else None, "distribution", scale, label, "default"))
    elif grid:
        out.append(Figure(metric, grid[0], grid[1] if len(grid) > 1 else None, "lines", scale, label, "default"))
    return out


def file_name(fig: Figure) -> str:
    parts = [fig.kind, fig.metric.replace(".", "_")]
    if fig.x:
        parts.append(f"vs_{fig.x}")
    if fig.second:
        parts.append(f"{'by' if fig.kind != 'heatmap' else 'and'}_{fig.second}")
    parts += [f"{k}_{v}" for k, v in fig.select]
    return "-".join(parts) + ".png"


def draw(fig: Figure, rows: list[dict], spec: Spec, folder: Path) -> Path | None:
    """Draw `fig` from the table's rows into `folder`; None if the metric is not there."""
    rows = [r for r in rows if r.get("status") == "ok" and r.get(fig.metric) is not None
            and all(r.get(k) == v for k, v in fig.select)]
    if not rows:
        return None
    plt = pyplot()
    f, ax = plt.subplots(figsize=(7, 4.5))
    draws = {d.name for d in spec.draws}
    if fig.kind == "distribution":
        _distribution(ax, fig, rows)
    elif fig.kind == "heatmap":
        _heatmap(f, ax, fig, rows)
    elif fig.x in draws:
        _scatter(ax, fig, rows)
    else:
        _lines(ax, fig, rows)
    title = spec.description or spec.name
    if fig.select:
        title += " (" + ", ".join(f"{k} = {v}" for k, v in fig.select) + ")"
    ax.set_title(title if len(title) < 90 else title[:87] + "...", fontsize=9)
    f.tight_layout()
    path = Path(folder) / file_name(fig)
    save_figure(f, path)
    return path


def _values(rows, name):
    return list(dict.fromkeys(r[name] for r in rows))


def _lines(ax, fig, rows):
    groups = _values(rows, fig.second) if fig.second else [None]
    xs = _values(rows, fig.x)
    numeric = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in xs)
    positions = {x: (x if numeric else i) for i, x in enumerate(xs)}
    for g in groups:
        pts = []
        for x in xs:
            v = [r[fig.metric] * fig.scale for r in rows if r[fig.x] == x and (g is None or r[fig.second] == g)]
            if v:
                pts.append((positions[x], np.mean(v), np.min(v), np.max(v)))
        if not pts:
            continue
        p = np.array(pts)
        label = None if g is None else f"{fig.second} = {g}"
        line, = ax.plot(p[:, 0], p[:, 1], "o-", label=label)
        if np.any(p[:, 3] > p[:, 2]):
            ax.fill_between(p[:, 0], p[:, 2], p[:, 3], color=line.get_color(), alpha=0.15)
    if not numeric:
        ax.set_xticks(range(len(xs)), [str(x) for x in xs])
    ax.set_xlabel(fig.x)
    ax.set_ylabel(fig.label)
    ax.grid(alpha=0.3)
    if fig.second:
        ax.legend(fontsize=8)


def _scatter(ax, fig, rows):
    groups = _values(rows, fig.second) if fig.second else [None]
    for g in groups:
        sel = [r for r in rows if g is None or r[fig.second] == g]
        ax.plot([r[fig.x] for r in sel], [r[fig.metric] * fig.scale for r in sel], ".", alpha=0.6,
                label=None if g is None else f"{fig.second} = {g}")
    ax.set_xlabel(fig.x)
    ax.set_ylabel(fig.label)
    ax.grid(alpha=0.3)
    if fig.second:
        ax.legend(fontsize=8)


def _heatmap(f, ax, fig, rows):
    xs, ys = _values(rows, fig.x), _values(rows, fig.second)
    grid = np.full((len(ys), len(xs)), np.nan)
    for j, y in enumerate(ys):
        for i, x in enumerate(xs):
            v = [r[fig.metric] * fig.scale for r in rows if r[fig.x] == x and r[fig.second] == y]
            if v:
                grid[j, i] = np.mean(v)
    im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
    for j in range(len(ys)):
        for i in range(len(xs)):
            if np.isfinite(grid[j, i]):
                ax.text(i, j, f"{grid[j, i]:.3g}", ha="center", va="center", fontsize=7, color="w")
    ax.set_xticks(range(len(xs)), [f"{x:g}" if isinstance(x, float) else str(x) for x in xs])
    ax.set_yticks(range(len(ys)), [f"{y:g}" if isinstance(y, float) else str(y) for y in ys])
    ax.set_xlabel(fig.x)
    ax.set_ylabel(fig.second)
    f.colorbar(im, ax=ax, label=fig.label)


def _distribution(ax, fig, rows):
    groups = _values(rows, fig.second) if fig.second else [None]
    values = [np.array([r[fig.metric] * fig.scale for r in rows if g is None or r[fig.second] == g]) for g in groups]
    edges = np.histogram_bin_edges(np.concatenate(values), bins=30)
    for g, v in zip(groups, values):
        name = "all runs" if g is None else f"{fig.second} = {g}"
        ax.hist(v, bins=edges, histtype="step", linewidth=1.5,
                label=f"{name}: median {np.median(v):.3g}, 5-95 % {np.percentile(v, 5):.3g}-{np.percentile(v, 95):.3g}")
    ax.set_xlabel(fig.label)
    ax.set_ylabel("runs")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
