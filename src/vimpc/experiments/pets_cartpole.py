"""Reproduction ``pets-cartpole``: PETS, PaETS and MPPI on cart-pole swing-up.

Okada & Taniguchi 2019 (https://arxiv.org/abs/1907.04202), sec. 5, after the PETS
benchmark of Chua et al. 2018 (https://arxiv.org/abs/1805.12114), on a 2-core CPU
budget (:data:`CARTPOLE_SETTINGS`: 100 samples x 5 iterations, P = 5, H = 20,
150-step episodes, members 3 x 128), 3 seeds, 10 episodes after one random episode,
against the oracle planner. The runs go through :mod:`vimpc.experiments._mbrl`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vimpc import progress
from vimpc.experiments._mbrl import PLANNERS, learning_curve_figure, run_one, summarize

#: ``--set`` strings of the cart-pole runs (a CPU-sized PETS budget).
CARTPOLE_SETTINGS = (
    "episodes=10",
    "rollouts_per_sample=5",
    "num_members=5",
    "hidden=128,128,128",
    "task.episode_length=150",
    "train.max_epochs=50",
)
CARTPOLE_QUICK = ("episodes=3", "task.episode_length=60", "train.max_epochs=10")


def pets_cartpole(*, quick: bool, out_dir: Path, seed: int = 0) -> dict[str, Any]:
    """PETS, PaETS and MPPI on cart-pole swing-up, 3 seeds, against the oracle.

    Args:
        quick: one seed, 3 episodes of 60 steps, 10 training epochs.
        out_dir: where each run's checkpoints and the learning-curve figure go.
        seed: the first seed (the full run uses seed, seed + 1, seed + 2).

    Returns:
        ``{"rows": [...], "figures": [...], "settings": [...]}``.
    """
    out_dir = Path(out_dir)
    settings = CARTPOLE_SETTINGS + (CARTPOLE_QUICK if quick else ())
    seeds = [seed] if quick else [seed, seed + 1, seed + 2]
    # Quick and full runs are cached apart (their configs differ).
    root = out_dir / "quick" if quick else out_dir
    rows = []
    progress.set_total(len(PLANNERS) * len(seeds))
    for planner in PLANNERS:
        results = [
            run_one(
                task="cartpole_swingup",
                planner=planner,
                seed=s,
                settings=settings,
                out_dir=root / f"{planner}-seed{s}",
            )
            for s in seeds
        ]
        row = summarize(results, planner)
        row["paper"] = {}
        rows.append(row)
    figure = learning_curve_figure(
        rows, out_dir / "learning_curves.png", "cartpole_swingup"
    )
    return {"rows": rows, "figures": [figure], "settings": list(settings)}
