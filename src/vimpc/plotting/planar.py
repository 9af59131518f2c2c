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


def route_note(task) -> str:
    """The meaning of the task's route labels, one line for a figure.

    Labels have one letter per route point (:mod:`vimpc.routes`); a task with
    ``route_names`` names them (``pointmass_wall``: above / below the wall).
    """
    names = task.route_names() if hasattr(task, "route_names") else {}
    if names:
        return (
            f"routes: {names.get('L', 'L')} / {names.get('R', 'R')} = the side of the "
            "wall's centre that a path passes"
        )
    if not task.route_points():
        return ""
    return (
        "route label: one letter per obstacle, in the numbered order; L = the path "
        "passes left of it, R = right of it (travelling from start to goal)"
    )


def draw_scene(ax, task, *, number: bool = False) -> None:
    """Obstacles, wall, start and goal of a planar task, on equal axes without ticks.

    Args:
        ax: matplotlib axes.
        task: a :class:`~vimpc.tasks.base.Planar` task.
        number: write each obstacle's position in the route labels on it.
    """
    square = getattr(task, "obstacle_shape", "circle") == "square"
    for index, (cx, cy, radius) in enumerate(getattr(task, "obstacles", ())):
        label = "obstacle" if index == 0 else None
        if square:  # (cx, cy, half-side)
            patch = plt.Rectangle(
                (cx - radius, cy - radius),
                2 * radius,
                2 * radius,
                color="0.35",
                label=label,
            )
        else:
            patch = plt.Circle((cx, cy), radius, color="0.35", label=label)
        patch.set_zorder(2)
        ax.add_patch(patch)
        if number:
            ax.text(
                cx, cy, str(index + 1), color="w", fontsize=7, ha="center", va="center"
            )
    if hasattr(task, "wall_x"):
        ax.plot(
            [task.wall_x, task.wall_x],
            list(task.wall_y),
            color="0.2",
            lw=4,
            zorder=2,
            label="wall",
        )
    ax.plot(*task.start, "o", color="k", ms=8, zorder=5, label="start")
    ax.plot(*task.goal, "*", color="gold", mec="k", ms=16, zorder=5, label="goal")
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
    draw_scene(ax, task, number=True)
    paths = task.positions(np.asarray(plan["sample_states"]))
    weights = np.asarray(plan["sample_weights"])
    wmax = weights.max() if weights.size else 1.0
    for index, (path, w) in enumerate(zip(paths, weights, strict=True)):
        ax.plot(
            path[:, 0],
            path[:, 1],
            color="tab:blue",
            lw=0.6,
            alpha=float(0.05 + 0.5 * w / wmax),
            zorder=3,
            label="posterior draws" if index == 0 else None,
        )
    # A few components (mixture components, Stein particles) are drawn by weight;
    # one is the plan itself, and hundreds (SMC's particles) would hide the draws.
    if 1 < len(plan.get("component_weights", ())) <= MAX_DRAWN_COMPONENTS:
        comps = task.positions(np.asarray(plan["component_states"]))
        drawn = False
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
                    label=None if drawn else "components (width: weight)",
                )
                drawn = True
    else:
        path = task.positions(np.asarray(plan["plan_states"]))
        ax.plot(path[:, 0], path[:, 1], color="tab:red", lw=3, zorder=4, label="plan")
    if title is None:
        mass = ", ".join(
            f"{k}:{v:.2f}" for k, v in list(plan.get("mode_mass", {}).items())[:3]
        )
        title = f"{plan['planner_name']}  modes={plan.get('modes', '?')}\n{mass}"
    ax.set_title(title, fontsize=9)


def _finish(fig, axes, task, *, with_routes: bool = True) -> None:
    # One legend (the panels share their artists' meaning) and the route note.
    handles, labels = axes[-1].get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    fig.legend(
        list(unique.values())[:14],
        list(unique)[:14],
        loc="outside right upper",
        fontsize=7,
    )
    note = route_note(task) if with_routes else ""
    if note:
        fig.supxlabel(note, fontsize=7)


def plan_figure(plans: Sequence[Mapping[str, Any]], path: str | os.PathLike) -> Path:
    """One panel per plan, side by side, with a legend and the route labels' meaning.

    Args:
        plans: dicts of :func:`vimpc.experiments.planning.open_loop`.
        path: destination (written atomically); its suffix picks the format.

    Returns:
        The path written.
    """
    fig, axes = plt.subplots(
        1,
        len(plans),
        figsize=(3.6 * len(plans) + 1.8, 4.2),
        squeeze=False,
        layout="constrained",
    )
    for ax, plan in zip(axes[0], plans, strict=True):
        draw_plan(ax, plan)
    _finish(fig, axes[0], plans[0]["task"])
    return save(fig, path)


def episodes_figure(
    task,
    runs: Mapping[str, np.ndarray],
    path: str | os.PathLike,
    *,
    routes: Mapping[str, Sequence[str]] | None = None,
) -> Path:
    """Closed-loop paths, one panel per planner, with a legend.

    Args:
        task: the planar task.
        runs: ``{planner: states[E, T + 1, nx]}``.
        path: destination (written atomically); its suffix picks the format.
        routes: ``{planner: [route label of each episode]}`` for the legend (the
            labels' meaning is written under the panels).

    Returns:
        The path written.
    """
    fig, axes = plt.subplots(
        1,
        len(runs),
        figsize=(3.6 * len(runs) + 1.8, 4.2),
        squeeze=False,
        layout="constrained",
    )
    for ax, (name, states) in zip(axes[0], runs.items(), strict=True):
        draw_scene(ax, task, number=routes is not None)
        labels = (routes or {}).get(name)
        for index, xy in enumerate(task.positions(np.asarray(states))):
            label = f"episode {index}" + (f": {labels[index]}" if labels else "")
            ax.plot(xy[:, 0], xy[:, 1], lw=1.2, alpha=0.7, zorder=3, label=label)
        ax.set_title(name, fontsize=9)
    _finish(fig, axes[0], task, with_routes=routes is not None)
    return save(fig, path)
