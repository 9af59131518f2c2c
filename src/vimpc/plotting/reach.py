"""Fig. 3 of Lambert et al. 2020: end-effector trajectories of the reaching trials.

Lambert et al., *Stein Variational Model Predictive Control*, CoRL 2020,
https://arxiv.org/abs/2011.07641, fig. 3: per planner, the end effector's path seen
from above among the obstacles, and its coordinates relative to the goal over the
episode (the goal dashed at 0).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from vimpc.plotting import plt, save


def reach_figure(
    end_effector: Mapping[str, np.ndarray],
    goal: np.ndarray,
    footprints: Sequence[np.ndarray],
    path: str | os.PathLike,
    *,
    dt: float = 1.0,
) -> Path:
    """One row per planner: the top view of the paths and ``e - g`` over time.

    Args:
        end_effector: planner label -> ``[E, T + 1, 3]`` end-effector positions (m).
        goal: ``[3]`` the goal.
        footprints: top-view obstacle outlines, each ``[k, 2]``.
        path: the figure file.
        dt: seconds per step (the time axis).

    Returns:
        The path written.
    """
    labels = list(end_effector)
    fig, axes = plt.subplots(
        len(labels), 4, figsize=(15, 3.2 * len(labels)), squeeze=False
    )
    goal = np.asarray(goal, np.float64)
    for row, label in enumerate(labels):
        ee = np.asarray(end_effector[label], np.float64)
        top = axes[row, 0]
        for outline in footprints:
            top.fill(outline[:, 0], outline[:, 1], color="0.6", alpha=0.8, lw=0)
        for trial in ee:
            top.plot(trial[:, 0], trial[:, 1], lw=1.0, alpha=0.7)
        top.plot(*ee[0, 0, :2], "ko", ms=4, label="start")
        top.plot(*goal[:2], "rx", ms=8, mew=2, label="goal")
        top.set_aspect("equal")
        top.set_xlabel("x (m)")
        top.set_ylabel(f"{label}\ny (m)")
        if row == 0:
            top.legend(fontsize=7, loc="upper right")
            top.set_title("end effector, top view")
        time = np.arange(ee.shape[1]) * dt
        for axis, name in enumerate("xyz"):
            ax = axes[row, axis + 1]
            for trial in ee:
                ax.plot(time, trial[:, axis] - goal[axis], lw=1.0, alpha=0.7)
            ax.axhline(0.0, color="r", ls="--", lw=1.0)
            ax.set_xlabel("time (s)")
            ax.set_ylabel(f"{name} - goal (m)")
            if row == 0:
                ax.set_title(f"{name} relative to the goal")
    fig.suptitle(
        "7-DOF reaching: end-effector trajectories of every trial "
        "(Lambert et al. 2020, fig. 3)"
    )
    fig.tight_layout()
    return save(fig, path)
