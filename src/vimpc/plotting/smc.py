"""Fig. 4.1 of Piché et al. 2019: planned particle paths of SIR, SIS and CEM.

Piché et al., *Probabilistic Planning with Sequential Monte Carlo Methods*, ICLR 2019,
https://arxiv.org/abs/1811.00353, sec. 4.1. A darker blue marks a path with a larger
weight, as in the paper's figure.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from vimpc.plotting import plt, save
from vimpc.plotting.planar import draw_scene

TITLES = {
    "smc-sir": "SMCP-SIR",
    "smc-sis": "SMCP-SIS",
    "cem": "CEM",
}


def draw_particles(
    ax, task, states: np.ndarray, weights: np.ndarray, *, title: str = ""
) -> None:
    """Draw weighted particle paths on the wall scene.

    Args:
        ax: matplotlib axes.
        task: the wall task (``wall_x``, ``wall_y``, ``start``, ``goal``, ``bounds``).
        states: ``[S, T + 1, nx]`` particle paths.
        weights: ``[S]`` non-negative weights (normalised here).
        title: axes title.
    """
    draw_scene(ax, task)
    paths = np.asarray(task.positions(np.asarray(states)), np.float64)
    weights = np.asarray(weights, np.float64)
    weights = weights / weights.max() if weights.max() > 0 else np.ones_like(weights)
    # Light paths first, so that heavy ones stay on top.
    for i in np.argsort(weights):
        if weights[i] < 1e-4:
            continue
        ax.plot(
            paths[i, :, 0],
            paths[i, :, 1],
            color=plt.cm.Blues(0.25 + 0.75 * weights[i]),
            lw=0.7,
            alpha=float(0.1 + 0.6 * weights[i]),
            zorder=4,
        )
    ax.set_title(title, fontsize=10)


def draw_toy(
    task,
    paths: Mapping[str, Sequence[tuple[np.ndarray, np.ndarray]]],
    path: str | os.PathLike,
    *,
    notes: Mapping[str, Sequence[str]] | None = None,
) -> Path:
    """The three panels of fig. 4.1, one column per method, one row per seed.

    Args:
        task: the wall task.
        paths: ``label -> [(states[S, T + 1, nx], weights[S]), ...]`` (one entry per
            seed) for ``smc-sir``, ``smc-sis`` and ``cem``.
        path: the image file to write (atomically).
        notes: optional ``label -> [text per seed]`` added under each panel's title.

    Returns:
        The path written.
    """
    labels = [label for label in TITLES if label in paths]
    rows = max(len(paths[label]) for label in labels)
    fig, axes = plt.subplots(
        rows, len(labels), figsize=(4 * len(labels), 4.2 * rows), squeeze=False
    )
    for col, label in enumerate(labels):
        for row, (states, weights) in enumerate(paths[label]):
            texts = (notes or {}).get(label, ())
            title = TITLES[label] + (f"\n{texts[row]}" if row < len(texts) else "")
            draw_particles(axes[row, col], task, states, weights, title=title)
    return save(fig, path)


__all__ = ["draw_particles", "draw_toy"]
