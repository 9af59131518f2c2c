"""Figures of a sweep: bars with 95 % intervals, learning curves with 95 % bands.

As Okada & Taniguchi 2019 (https://arxiv.org/abs/1907.04202) fig. 5 (means over
trials with 95 % confidence intervals) and fig. 4 (curves over seeds); the
intervals are Student-t intervals of the mean over seeds
(:func:`vimpc.stats.mean_interval`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from vimpc.plotting import save  # noqa: E402


def bar_chart(
    bars: Sequence[tuple[str, Mapping[str, Any]]],
    path: str | Path,
    *,
    title: str = "",
    ylabel: str = "",
) -> Path:
    """One bar per cell: its mean, the 95 % interval as an error bar, the seeds as dots.

    Args:
        bars: ``(label, stat)`` with ``stat`` from :func:`vimpc.stats.mean_interval`
            plus ``values`` (the per-seed values).
        path: output file.
        title: figure title.
        ylabel: y-axis label.

    Returns:
        The path written.
    """
    width = max(4.0, 0.6 * len(bars) + 1.5)
    fig, ax = plt.subplots(figsize=(min(width, 16.0), 4.0))
    x = np.arange(len(bars))
    means = [stat["mean"] for _, stat in bars]
    halves = [
        stat["half_width"] if math.isfinite(stat["half_width"]) else 0.0
        for _, stat in bars
    ]
    ax.bar(x, means, yerr=halves, capsize=4, color="C0", alpha=0.7, ecolor="black")
    for index, (_, stat) in enumerate(bars):
        values = stat.get("values", [])
        ax.plot(
            np.full(len(values), index, np.float64),
            values,
            "o",
            color="black",
            markersize=3,
            alpha=0.6,
        )
    ax.set_xticks(x)
    ax.set_xticklabels([label for label, _ in bars], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title + " (mean, 95 % CI over seeds)", fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return save(fig, Path(path))


def curve_bands(
    curves: Mapping[str, Sequence[Sequence[float]]],
    path: str | Path,
    *,
    title: str = "",
    ylabel: str = "",
    xlabel: str = "episode",
) -> Path:
    """Mean curve per cell with its 95 % Student-t band over seeds.

    Args:
        curves: label -> ``[seeds][points]`` (each seed cut to the shortest).
        path: output file.
        title: figure title.
        ylabel: y-axis label.
        xlabel: x-axis label.

    Returns:
        The path written.
    """
    from vimpc import stats

    fig, ax = plt.subplots(figsize=(6.5, 4.0))
    for index, (label, runs) in enumerate(curves.items()):
        runs = [list(r) for r in runs if len(r)]
        if not runs:
            continue
        length = min(len(r) for r in runs)
        data = np.asarray([r[:length] for r in runs], np.float64)
        x = np.arange(1, length + 1)
        mean = data.mean(axis=0)
        color = f"C{index % 10}"
        ax.plot(x, mean, color=color, label=f"{label} ({len(runs)} seeds)")
        if len(runs) > 1:
            half = np.asarray(
                [stats.mean_interval(data[:, j])["half_width"] for j in range(length)]
            )
            ax.fill_between(x, mean - half, mean + half, color=color, alpha=0.2)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title + " (mean, 95 % CI band)", fontsize=10)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)
    fig.tight_layout()
    return save(fig, Path(path))


__all__ = ["bar_chart", "curve_bands"]
