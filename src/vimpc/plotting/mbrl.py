"""Learning-curve figures of the model-based RL loop (PETS, PaETS, MPPI).

Okada & Taniguchi 2019 (https://arxiv.org/abs/1907.04202), fig. 4: episode return
against episodes, the mean over seeds with the min-max band, and the oracle planner
(true dynamics) as a dashed line.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from vimpc.plotting import save  # noqa: E402


def learning_curves(
    curves: Mapping[str, Sequence[Sequence[float]]],
    path: str | Path,
    *,
    oracle: Mapping[str, float] | None = None,
    title: str = "",
    ylabel: str = "episode return",
    first_episode: int = 1,
) -> Path:
    """Draw returns per episode for several methods and save the figure.

    Args:
        curves: method label -> ``[seeds][episodes]`` returns (ragged seeds allowed;
            each seed is truncated to the shortest).
        path: output file (PNG).
        oracle: method label -> oracle return (dashed line in the method's colour).
        title: figure title.
        ylabel: y-axis label.
        first_episode: the episode number of each run's first value (0 when the
            random-data episode leads the curve).

    Returns:
        The path written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for index, (label, runs) in enumerate(curves.items()):
        color = f"C{index}"
        runs = [list(r) for r in runs if len(r)]
        if not runs:
            continue
        length = min(len(r) for r in runs)
        data = np.asarray([r[:length] for r in runs], np.float64)
        x = np.arange(first_episode, first_episode + length)
        ax.plot(x, data.mean(axis=0), color=color, label=f"{label} ({len(runs)} seeds)")
        if len(runs) > 1:
            ax.fill_between(
                x, data.min(axis=0), data.max(axis=0), color=color, alpha=0.2
            )
        if oracle and oracle.get(label) is not None:
            ax.axhline(
                oracle[label],
                color=color,
                linestyle="--",
                linewidth=1.0,
                label=f"{label} oracle",
            )
    ax.set_xlabel("episode" + (" (0: random actions)" if first_episode == 0 else ""))
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:  # no curves (e.g. zero episodes): no legend
        ax.legend(fontsize=8)
    fig.tight_layout()
    return save(fig, path)
