"""2-D figures: planned trajectory distributions (Okada & Taniguchi fig. 1) and episodes."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vimpc.plotting import plt, save

#: Plans with more components than this are drawn by their plan alone.
MAX_DRAWN_COMPONENTS = 32


def draw_scene(ax, task) -> None:
    """Obstacles, wall, start and goal of a planar task, on equal axes without ticks."""
    square = getattr(task, "obstacle_shape", "circle") == "square"
    for cx, cy, radius in getattr(task, "obstacles", ()):
        if square:  # (cx, cy, half-side)
            patch = plt.Rectangle(
                (cx - radius, cy - radius), 2 * radius, 2 * radius, color="0.35"
            )
        else:
            patch = plt.Circle((cx, cy), radius, color="0.35")
        patch.set_zorder(2)
        ax.add_patch(patch)
    if hasattr(task, "wall_x"):
        ax.plot(
            [task.wall_x, task.wall_x], list(task.wall_y), color="0.2", lw=4, zorder=2
        )
    ax.plot(*task.start, "o", color="k", ms=8, zorder=5)
    ax.plot(*task.goal, "*", color="gold", mec="k", ms=16, zorder=5)
    lo, hi = task.bounds
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def draw_plan(ax, plan: Mapping[str, Any], *, title: str | None = None) -> None:
    """Draw one open-loop plan: posterior samples, then its components or the plan.

    Args:
        ax: matplotlib axes.
        plan: the dict of :func:`vimpc.experiments.planning.open_loop`.
        title: axes title (default: planner name, modes and mode mass).
    """
    task = plan["task"]
    draw_scene(ax, task)
    paths = task.positions(np.asarray(plan["sample_states"]))
    weights = np.asarray(plan["sample_weights"])
    wmax = weights.max() if weights.size else 1.0
    for path, w in zip(paths, weights, strict=True):
        ax.plot(
            path[:, 0],
            path[:, 1],
            color="tab:blue",
            lw=0.6,
            alpha=float(0.05 + 0.5 * w / wmax),
            zorder=3,
        )
    # A few components (mixture components, Stein particles) are drawn by weight;
    # one is the plan itself, and hundreds (SMC's particles) would hide the draws.
    if 1 < len(plan.get("component_weights", ())) <= MAX_DRAWN_COMPONENTS:
        comps = task.positions(np.asarray(plan["component_states"]))
        for path, pi in zip(comps, plan["component_weights"], strict=True):
            if pi > 1e-3:
                ax.plot(
                    path[:, 0],
                    path[:, 1],
                    color="tab:red",
                    lw=0.5 + 8 * float(pi),
                    alpha=0.9,
                    zorder=4,
                    solid_capstyle="round",
                )
    else:
        path = task.positions(np.asarray(plan["plan_states"]))
        ax.plot(path[:, 0], path[:, 1], color="tab:red", lw=3, zorder=4)
    if title is None:
        mass = ", ".join(
            f"{k}:{v:.2f}" for k, v in list(plan.get("mode_mass", {}).items())[:3]
        )
        title = f"{plan['planner_name']}  modes={plan.get('modes', '?')}\n{mass}"
    ax.set_title(title, fontsize=9)


def plan_figure(plans: Sequence[Mapping[str, Any]], path: str | os.PathLike) -> Path:
    """One panel per plan, side by side, saved atomically to ``path``."""
    fig, axes = plt.subplots(
        1, len(plans), figsize=(3.6 * len(plans), 3.9), squeeze=False
    )
    for ax, plan in zip(axes[0], plans, strict=True):
        draw_plan(ax, plan)
    return save(fig, path)


def episodes_figure(
    task, runs: Mapping[str, np.ndarray], path: str | os.PathLike
) -> Path:
    """Closed-loop paths, one panel per planner: ``runs[name] = states[E, T + 1, nx]``."""
    fig, axes = plt.subplots(
        1, len(runs), figsize=(3.6 * len(runs), 3.9), squeeze=False
    )
    for ax, (name, states) in zip(axes[0], runs.items(), strict=True):
        draw_scene(ax, task)
        for xy in task.positions(np.asarray(states)):
            ax.plot(xy[:, 0], xy[:, 1], lw=1.2, alpha=0.7, zorder=3)
        ax.set_title(name, fontsize=9)
    return save(fig, path)
