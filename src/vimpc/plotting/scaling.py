"""The figure of ``vimpc bench --scaling``: time per MPC step against N and H."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from vimpc.plotting import plt, save


def scaling_figure(
    records: Sequence[dict], path: str | os.PathLike, peers: Sequence[dict] = ()
) -> Path:
    """Log-log time per step against N (left) and H (right), one line per planner.

    Args:
        records: :func:`vimpc.experiments.bench_scaling.run` records.
        path: the figure file (its suffix picks the format).
        peers: peer points on the same sweeps (``benchmarks/peers/scaling.py``), each
            with ``label``, ``planner``, ``swept``, ``N``, ``H`` and ``median_ms``;
            drawn dashed, one line per label and planner.

    Returns:
        The path written.
    """
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, swept in zip(axes, ("N", "H"), strict=True):
        planners = sorted({r["planner"] for r in records if r["swept"] == swept})
        for planner in planners:
            points = sorted(
                (r[swept], r["median_ms"], r["N"], r["H"])
                for r in records
                if r["swept"] == swept and r["planner"] == planner
            )
            fixed = f"H={points[0][3]}" if swept == "N" else f"N={points[0][2]}"
            ax.plot(
                [p[0] for p in points],
                [p[1] for p in points],
                marker="o",
                label=f"vimpc {planner} ({fixed})",
            )
        for label, planner in sorted(
            {(r["label"], r["planner"]) for r in peers if r["swept"] == swept}
        ):
            points = sorted(
                (r[swept], r["median_ms"])
                for r in peers
                if r["swept"] == swept
                and (r["label"], r["planner"]) == (label, planner)
            )
            ax.plot(
                [p[0] for p in points],
                [p[1] for p in points],
                marker="s",
                linestyle="--",
                label=f"{label} ({planner})",
            )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("samples N" if swept == "N" else "horizon H")
        ax.set_ylabel("time per MPC step [ms]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    device = records[0].get("device", "?") if records else "?"
    title = "vimpc bench --scaling" + (" and peers" if peers else "")
    fig.suptitle(f"{title} ({device}, jax {records[0]['jax_version']})")
    return save(fig, path)
