"""Fig. 4.2, A.1 and A.2 of Piché et al. 2019: training curves, ESS, model NLL.

Piché et al., *Probabilistic Planning with Sequential Monte Carlo Methods*, ICLR 2019,
https://arxiv.org/abs/1811.00353, sec. 4.2 and app. A.8. Each curve is the mean over
seeds against environment steps with a shaded band (the bootstrap interval that
:func:`vimpc.experiments.smcp_mujoco.bootstrap_band` computes).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from vimpc.plotting import plt, save


def band_curves(
    curves: Mapping[str, Mapping[str, Sequence[float]]],
    path: str | Path,
    *,
    title: str = "",
    xlabel: str = "environment steps",
    ylabel: str = "episode return",
    colors: Mapping[str, str] | None = None,
) -> Path:
    """Mean curves with shaded bands, one per method, saved as a PNG.

    Args:
        curves: label -> ``{"x": [...], "mean": [...], "low": [...], "high": [...],
            "seeds": int}``; values may be None where no seed has data.
        path: output file.
        title: figure title.
        xlabel: x-axis label.
        ylabel: y-axis label.
        colors: label -> matplotlib colour (default: the cycle, in order), so that
            a method keeps its colour across figures.

    Returns:
        The path written.
    """
    path = Path(path)
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for index, (label, curve) in enumerate(curves.items()):
        x = np.asarray(curve["x"], np.float64)

        def values(name, curve=curve):
            return np.asarray(
                [np.nan if v is None else v for v in curve[name]], np.float64
            )

        mean, low, high = values("mean"), values("low"), values("high")
        if not np.isfinite(mean).any():
            continue
        color = (colors or {}).get(label, f"C{index}")
        ax.plot(x, mean, color=color, label=f"{label} ({curve['seeds']} seeds)")
        ax.fill_between(x, low, high, color=color, alpha=0.2, linewidth=0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return save(fig, path)


__all__ = ["band_curves"]
