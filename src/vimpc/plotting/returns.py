"""Distributions of episode returns per planner (Lambert et al. 2020, fig. 4).

Lambert et al., *Stein Variational Model Predictive Control*, CoRL 2020,
https://arxiv.org/abs/2011.07641, fig. 4: the cumulative rewards of every trial per
planner, with their mean and standard deviation.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from vimpc.plotting import plt, save


def returns_figure(
    returns: Mapping[str, np.ndarray],
    path: str | os.PathLike,
    *,
    title: str = "episode returns",
) -> Path:
    """Every trial's return per planner (violin and points), mean +- std marked.

    Args:
        returns: planner label -> ``[E]`` episode returns.
        path: the figure file.
        title: the figure title.

    Returns:
        The path written.
    """
    labels = list(returns)
    fig, ax = plt.subplots(figsize=(1.8 * len(labels) + 2, 4))
    rng = np.random.default_rng(0)  # fixed jitter: the same figure every run
    for index, label in enumerate(labels):
        values = np.asarray(returns[label], np.float64)
        if values.size > 1 and np.ptp(values) > 0:
            parts = ax.violinplot(values, [index], showextrema=False, widths=0.7)
            for body in parts["bodies"]:
                body.set_alpha(0.25)
        jitter = rng.uniform(-0.12, 0.12, values.size)
        ax.plot(index + jitter, values, "o", ms=4, alpha=0.8)
        std = values.std(ddof=1) if values.size > 1 else 0.0
        ax.errorbar(
            index + 0.3, values.mean(), yerr=std, fmt="s", color="k", capsize=4, ms=5
        )
    ax.set_xticks(range(len(labels)), labels)
    ax.set_ylabel("episode return (sum of rewards)")
    ax.set_title(title + " (squares: mean +- std)")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return save(fig, path)
