"""Figures of the SV-MPC paper: per-particle rollouts (fig. 2) and SV-TrajOpt (fig. 5).

Lambert et al., *Stein Variational Model Predictive Control*, CoRL 2020,
https://arxiv.org/abs/2011.07641.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from vimpc.plotting import save  # noqa: E402


def _draw_task(ax, task, background=None) -> None:
    lo, hi = task.bounds
    if background is not None:
        grid = np.linspace(lo, hi, 200)
        ax.imshow(
            background(grid),
            origin="lower",
            extent=(lo, hi, lo, hi),
            cmap="Greys",
            alpha=0.6,
        )
    square = getattr(task, "obstacle_shape", "circle") == "square"
    for cx, cy, r in task.obstacles:
        style = {
            "color": "0.35",
            "alpha": 0.8 if background is None else 0.0,
            "fill": background is None,
            "ec": "0.2",
            "lw": 0.8,
        }
        if square:  # (cx, cy, half-side)
            patch = plt.Rectangle((cx - r, cy - r), 2 * r, 2 * r, **style)
        else:
            patch = plt.Circle((cx, cy), r, **style)
        ax.add_patch(patch)
    ax.plot(*task.start, "o", color="tab:orange", ms=8, zorder=5)
    ax.plot(*task.goal, "x", color="red", ms=10, mew=3, zorder=5)
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def plot_particle_rollouts(
    task,
    positions: np.ndarray,
    weights: np.ndarray | None,
    path: str | Path,
    *,
    executed: np.ndarray | None = None,
    title: str = "SV-MPC",
    means: np.ndarray | None = None,
) -> str:
    """Fig. 2: sampled rollouts of every particle, one colour per particle.

    Args:
        task: a planar task (start, goal, obstacles, bounds).
        positions: ``[m, S, T + 1, 2]`` rollouts of each particle's policy samples.
        weights: ``[m]`` particle weights (line width of each particle's mean path).
        path: the PNG to write.
        executed: optional ``[T', 2]`` executed path.
        title: axis title.
        means: ``[m, T + 1, 2]`` each particle's mean path (default: its first
            rollout, ``positions[:, 0]``).

    Returns:
        The path written.
    """
    positions = np.asarray(positions)
    num = positions.shape[0]
    colours = plt.cm.rainbow(np.linspace(0, 1, num))
    fig, ax = plt.subplots(figsize=(5, 5))
    _draw_task(ax, task)
    for i in range(num):
        for path_i in positions[i]:
            ax.plot(path_i[:, 0], path_i[:, 1], color=colours[i], alpha=0.35, lw=0.8)
        if weights is not None:
            mean = positions[i, 0] if means is None else means[i]
            ax.plot(
                mean[:, 0],
                mean[:, 1],
                color=colours[i],
                lw=0.8 + 4.0 * float(weights[i]),
            )
    if executed is not None:
        ax.plot(executed[:, 0], executed[:, 1], color="k", lw=2)
    ax.set_title(title)
    return str(save(fig, path))


def plot_fig5(
    task, snapshots: Sequence[tuple[str, np.ndarray]], best: int, path: str | Path
) -> str:
    """Fig. 5: SV-TrajOpt particles (blue) over the cost map, the best one in green.

    Args:
        task: ``motion_planning_2d`` (``p_obs`` gives the background).
        snapshots: ``(title, positions[m, T + 1, 2])`` panels, the last one refined.
        best: index of the lowest-cost particle of the last panel.
        path: the PNG to write.

    Returns:
        The path written.
    """
    import jax.numpy as jnp

    def background(grid):
        xx, yy = np.meshgrid(grid, grid)
        pts = jnp.asarray(np.stack([xx, yy], axis=-1), jnp.float32)
        return np.asarray(task.p_obs(pts))

    fig, axes = plt.subplots(1, len(snapshots), figsize=(4 * len(snapshots), 4))
    for k, (ax, (title, positions)) in enumerate(
        zip(np.atleast_1d(axes), snapshots, strict=True)
    ):
        _draw_task(ax, task, background)
        for i, p in enumerate(np.asarray(positions)):
            last = k == len(snapshots) - 1
            colour = "tab:green" if last and i == best else "tab:blue"
            ax.plot(
                p[:, 0],
                p[:, 1],
                color=colour,
                lw=2.5 if colour == "tab:green" else 1.0,
                alpha=1.0 if colour == "tab:green" else 0.7,
                zorder=4 if colour == "tab:green" else 3,
            )
        ax.set_title(title)
    return str(save(fig, path))
