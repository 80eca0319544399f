"""matplotlib figures shaped like paper A's Figs. 7, 9 and 10: task-space paths of the
target and of every arm, tracking errors, and interaction forces. PNGs, written atomically."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..cosim import pyplot, save_figure
from .tables import ExperimentTables


MAX_POINTS = 5000  # rows a run figure plots per line: a 600 s run at 1 kHz drew 600,001 (15 s, 95 MB)


def run_figure(path: Path, tables: ExperimentTables, result) -> None:
    """Three panels for one run: (a) paths of the target, the references and the end
    effectors; (b) tracking errors |x - t| (solid) and |x - x_ref| (dashed); (c) the
    cuff force-sensor magnitude of each arm. Every line is drawn through at most
    MAX_POINTS rows, evenly spaced (the results file holds them all), so a long run's figure
    costs what a short one's does."""
    plt = pyplot()
    sc, tr = tables, result.trace
    every = -(-len(tr.time) // MAX_POINTS)
    time = tr.time[::every]

    def rows(ref: str) -> np.ndarray:
        return tr[ref][::every]

    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(15, 4.4))
    target = rows(sc.target) if sc.target else None
    if target is not None:
        ax1.plot(target[:, 0], target[:, 1], "k", lw=1.2, label="target")
    for role, arm in sc.arms.items():
        x = rows(f"{arm['arm']}.x")
        x_ref = rows(f"{arm['controller']}.x_ref")
        (line,) = ax1.plot(x[:, 0], x[:, 1], lw=1, label=f"{role} end effector")
        if target is None or not np.allclose(x_ref, target):
            ax1.plot(x_ref[:, 0], x_ref[:, 1], ":", color=line.get_color(), lw=1, label=f"{role} reference")
        if target is not None:
            ax2.plot(time, 1e3 * np.linalg.norm(x - target, axis=1), color=line.get_color(), lw=0.8,
                     label=f"{role} vs target")
        ax2.plot(time, 1e3 * np.linalg.norm(x - x_ref, axis=1), "--", color=line.get_color(), lw=0.8,
                 label=f"{role} vs its reference")
        ax3.plot(time, np.linalg.norm(rows(f"{arm['arm']}.f_sensor"), axis=1), color=line.get_color(), lw=0.8,
                 label=role)
    ax1.set(xlabel="x [m]", ylabel="y [m]", title=f"{result.scenario.name}: task-space paths", aspect="equal")
    ax2.set(xlabel="time [s]", ylabel="|e| [mm]", title="tracking errors")
    ax3.set(xlabel="time [s]", ylabel="|f_sensor| [N]", title="interaction force (hand on arm)")
    for ax in (ax1, ax2, ax3):
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def bar_figure(path: Path, table: dict, key: str, ylabel: str, title: str, paper: dict | None = None) -> None:
    """Grouped bars: experiments on the x axis, one bar per group, the paper's averages as markers."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    experiments = list(table)
    groups = sorted({g for ex in table.values() for g in ex})
    width = 0.8 / max(len(groups), 1)
    for i, g in enumerate(groups):
        ax.bar(np.arange(len(experiments)) + (i - (len(groups) - 1) / 2) * width,
               [table[ex][g][key] if g in table[ex] else np.nan for ex in experiments], width, label=g)
    if paper:
        ax2 = ax.twinx()
        ax2.plot(range(len(experiments)), [paper.get(ex, np.nan) for ex in experiments], "kD--", label="paper A")
        ax2.set_ylabel("paper A (its units)")
        ax2.legend(loc="upper right", fontsize=8)
    ax.set_xticks(range(len(experiments)), experiments)
    ax.set(ylabel=ylabel, title=title)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)
