"""Reproduction ``paets-locomotion``: fig. 4 of Okada & Taniguchi 2019 (MuJoCo).

Okada & Taniguchi 2019 (https://arxiv.org/abs/1907.04202), sec. 5 and fig. 4-5:
PaETS, PETS and MPPI on the MuJoCo tasks of table 3 with table 4's settings; only
``--quick`` (halfcheetah, a small budget) fits this CPU; the full command for a GPU
machine is in ``docs/mbrl.md``. The runs go through :mod:`vimpc.experiments._mbrl`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from vimpc import progress
from vimpc.experiments._mbrl import PLANNERS, learning_curve_figure, run_one, summarize

#: Table 4 (per task: horizon T and κ); K = 500, P = 20, U = 5, episode 1000, E = 5.
LOCOMOTION_TABLE4 = {
    "halfcheetah": {"horizon": 30, "kappa": 0.5},
    "ant": {"horizon": 30, "kappa": 0.25},
    "hopper": {"horizon": 60, "kappa": 0.5},
    "walker2d": {"horizon": 45, "kappa": 0.5},
}
LOCOMOTION_FULL = (
    "episodes=100",
    "rollouts_per_sample=20",
    "num_members=5",
    "hidden=200,200,200,200",
    "planner.num_samples=500",
    "planner.num_iterations=5",
    "task.episode_length=1000",
    # Without these the members never leave their initialisation on halfcheetah
    # with torques in [-5, 5] (hold-out MSE equal to predicting no change).
    "train.normalize_targets=true",
    "train.fixed_holdout=true",
)
#: The CPU budget of ``--quick`` (halfcheetah only, about 20 min on 2 cores): gym's
#: torque range [-1, 1] (``action_scale=1``; the paper's [-5, 5] makes the dynamics
#: too chaotic for a model fitted on ~3000 transitions to plan with, and the planner
#: exploits its errors: returns stay below the random policy's), five random
#: episodes, fixed-epoch fits on standardised state changes (PETS's own schedule: no
#: hold-out), 64 samples x 3 iterations, P = 2, H = 10, members 3 x 200.
LOCOMOTION_QUICK = (
    "episodes=10",
    "random_episodes=5",
    "rollouts_per_sample=2",
    "num_members=5",
    "hidden=200,200,200",
    "planner.num_samples=64",
    "planner.num_iterations=3",
    "planner.horizon=10",
    "task.episode_length=200",
    "task.action_scale=1.0",
    "train.max_epochs=40",
    "train.holdout_fraction=0",
    "train.normalize_targets=true",
)


def planner_settings(planner: str, task: str) -> tuple[str, ...]:
    """Per-planner settings of table 4 (κ for PaETS, horizon per task)."""
    table = LOCOMOTION_TABLE4.get(task)
    out = []
    if table is not None:
        out.append(f"planner.horizon={table['horizon']}")
        if planner == "paets":
            out.append(f"planner.kappa={table['kappa']}")
    return tuple(out)


def paets_locomotion(*, quick: bool, out_dir: Path, seed: int = 0) -> dict[str, Any]:
    """Fig. 4: PaETS vs PETS vs MPPI on the MuJoCo tasks (``--quick``: halfcheetah).

    Every run is followed by one oracle episode of the same length: the same planner
    (P = 1) planning with MuJoCo itself (``mujoco.rollout``, see
    :class:`vimpc.models.mujoco.MujocoModel`).

    Args:
        quick: halfcheetah only, one seed, the shorter settings of
            ``LOCOMOTION_QUICK``.
        out_dir: where each run's checkpoints and the figures go.
        seed: the first seed (the full run uses 8 seeds from it).

    Returns:
        ``{"rows": [...], "figures": [...]}``.
    """
    out_dir = Path(out_dir)
    tasks = ("halfcheetah",) if quick else tuple(LOCOMOTION_TABLE4)
    seeds = [seed] if quick else [seed + i for i in range(8)]
    root = out_dir if quick else out_dir / "full"
    rows, figures = [], []
    progress.set_total(len(tasks) * len(PLANNERS) * len(seeds))
    for task in tasks:
        task_rows = []
        for planner in PLANNERS:
            extra = planner_settings(planner, task)
            settings = (
                LOCOMOTION_QUICK + extra[1:] if quick else LOCOMOTION_FULL + extra
            )
            results = [
                run_one(
                    task=task,
                    planner=planner,
                    seed=s,
                    settings=settings,
                    out_dir=root / task / f"{planner}-seed{s}",
                )
                for s in seeds
            ]
            row = summarize(results, planner)
            row["task"] = task
            row["paper"] = {}
            task_rows.append(row)
        figures.append(
            learning_curve_figure(
                task_rows, out_dir / f"{task}_learning_curves.png", task
            )
        )
        rows += task_rows
    return {"rows": rows, "figures": figures}
