"""Model-based RL reproductions: ``pets-cartpole`` and ``paets-locomotion``.

Okada & Taniguchi 2019 (https://arxiv.org/abs/1907.04202), sec. 5 and fig. 4-5: PaETS
= VIMPC('CEM', 'GMM(M=5)', True), PETS = VIMPC('CEM', 'GMM(M=1)', False) and MPPI =
VIMPC('MPPI', 'GMM(M=1)', False), all planning with the same probabilistic ensemble
and TS1, learning curves against the oracle planner (the same planner with the true
dynamics).

* ``pets-cartpole``: the PETS benchmark on a 2-core CPU budget (see
  :data:`CARTPOLE_SETTINGS`: 100 samples x 5 iterations, P = 5, H = 20, 150-step
  episodes, members 3 x 128), 3 seeds, 10 episodes after one random episode.
* ``paets-locomotion``: the MuJoCo tasks of table 3 with table 4's settings; only
  ``--quick`` (halfcheetah, a small budget) fits this CPU; the full command for a GPU
  machine is in ``docs/mbrl.md``.

Every row carries ``returns_by_episode`` (``[seed][episode]``, MPC episodes only),
``random_return`` per seed and ``oracle_return``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jax
import numpy as np

from vimpc.experiments.bench import git_commit
from vimpc.experiments.provenance import code_version
from vimpc.io import write_json
from vimpc.rl.checkpoint import CHECKPOINT
from vimpc.rl.config import LoopConfig, apply_overrides
from vimpc.rl.loop import CONFIG_FILE, oracle_episodes, train

PLANNERS = ("pets", "paets", "mppi")

#: ``--set`` strings of the cart-pole runs (a CPU-sized PETS budget).
CARTPOLE_SETTINGS = (
    "episodes=10",
    "num_particles=5",
    "num_members=5",
    "hidden=128,128,128",
    "task.episode_length=150",
    "train.max_epochs=50",
)
CARTPOLE_QUICK = ("episodes=3", "task.episode_length=60", "train.max_epochs=10")

#: Table 4 (per task: horizon T and κ); K = 500, P = 20, U = 5, episode 1000, E = 5.
LOCOMOTION_TABLE4 = {
    "halfcheetah": {"horizon": 30, "kappa": 0.5},
    "ant": {"horizon": 30, "kappa": 0.25},
    "hopper": {"horizon": 60, "kappa": 0.5},
    "walker2d": {"horizon": 45, "kappa": 0.5},
}
LOCOMOTION_FULL = (
    "episodes=100",
    "num_particles=20",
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
    "num_particles=2",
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


def _run_code_version(out_dir: Path) -> str | None:
    """The code version stored in a run directory's ``config.json`` (None if none)."""
    try:
        meta = json.loads((out_dir / CONFIG_FILE).read_text())
    except (OSError, ValueError):
        return None
    return meta.get("code_version") if isinstance(meta, dict) else None


def _resolved(config: dict[str, Any]) -> dict[str, Any] | None:
    try:
        return LoopConfig.from_dict(config).to_dict()
    except (TypeError, ValueError):
        return None


def run_one(
    *,
    task: str,
    planner: str,
    seed: int,
    settings: tuple[str, ...],
    out_dir: Path,
    oracle: bool = True,
    progress: bool = False,
) -> dict[str, Any]:
    """One MBRL run (and its oracle episode), cached as ``result.json`` in ``out_dir``.

    The cached result is returned when its config and its ``code_version``
    (:func:`vimpc.experiments.provenance.code_version`) match the current ones; a
    checkpoint is resumed only if ``config.json`` names the current code version,
    and otherwise the run starts afresh.

    Returns:
        ``{"planner", "seed", "returns", "random_return", "oracle_return",
        "code_version", ...}``.
    """
    out_dir = Path(out_dir)
    result_file = out_dir / "result.json"
    config = apply_overrides(LoopConfig(task=task, planner=planner), settings)
    version = code_version()
    if result_file.is_file():
        cached = json.loads(result_file.read_text())
        # Through from_dict, so that settings added since (at their defaults) match.
        stored = cached.get("config")
        if (
            stored is not None
            and _resolved(stored) == config.to_dict()
            and cached.get("code_version") == version
        ):
            return cached

    def show(event):
        if progress and event["event"] == "episode":
            print(
                f"[{task} {planner} seed {seed}] episode {event['episode']} "
                f"return {event['return']:.1f} ({event['time_s']:.0f} s)",
                flush=True,
            )

    key = jax.random.key(seed)
    checkpoint = out_dir / CHECKPOINT
    resume = checkpoint.is_file() and _run_code_version(out_dir) == version
    if checkpoint.is_file() and not resume:
        # Episodes of other code must not be continued (nor survive a kill).
        checkpoint.unlink()
    _, metrics = train(
        key,
        config,
        out_dir=out_dir,
        resume=resume,
        progress_fn=show,
        extra_config={"seed": seed, "commit": git_commit(), "code_version": version},
    )
    kinds = metrics["kind"]
    returns = metrics["return"][kinds == "mpc"].tolist()
    oracle_return = None
    if oracle:
        episodes = oracle_episodes(jax.random.fold_in(key, 7), config, num_episodes=1)
        oracle_return = float(np.mean([e.total_return for e in episodes]))
    result = {
        "task": task,
        "planner": planner,
        "seed": seed,
        "returns": returns,
        "random_return": float(metrics["return"][kinds == "random"].mean()),
        "oracle_return": oracle_return,
        "ms_per_step_median": float(
            np.nanmedian(metrics["ms_per_step_median"][kinds == "mpc"])
        )
        if returns
        else None,
        "config": config.to_dict(),
        "code_version": version,
    }

    write_json(result_file, result)
    return result


def summarize(
    results: list[dict[str, Any]], label: str, threshold: float = 0.9
) -> dict[str, Any]:
    """One reproduction row from the runs of one planner (several seeds).

    ``episodes_to_90pct_oracle`` is, per seed, the first MPC episode (1-based) whose
    return is at least ``oracle - (1 - threshold) * |oracle|``, with ``oracle`` the
    mean oracle return over seeds (``threshold * oracle`` when it is positive, and
    still below the oracle when it is negative); None where no episode gets there.

    Args:
        results: :func:`run_one` results of one planner, one per seed.
        label: the row's label.
        threshold: the fraction of the oracle's return to reach.

    Returns:
        The row (``returns_by_episode``, ``oracle_return``, ``mean_return`` of the
        last episodes, ``episodes_to_90pct_oracle``, ...).
    """
    returns = [r["returns"] for r in results]
    oracles = [r["oracle_return"] for r in results if r["oracle_return"] is not None]
    oracle = float(np.mean(oracles)) if oracles else None
    row: dict[str, Any] = {
        "label": label,
        "seeds": [r["seed"] for r in results],
        "returns_by_episode": returns,
        "random_return": [r["random_return"] for r in results],
        "oracle_return": oracle,
        "oracle_returns": oracles,
        "mean_return": float(np.mean([r[-1] for r in returns]))
        if returns and all(returns)
        else None,
        "best_return": [float(max(r)) if r else None for r in returns],
        "ms_per_step_median": float(
            np.median(
                [
                    r["ms_per_step_median"]
                    for r in results
                    if r["ms_per_step_median"] is not None
                ]
            )
        )
        if any(r["ms_per_step_median"] is not None for r in results)
        else None,
    }
    if oracle is not None:
        # For a negative oracle, threshold * oracle would lie above the oracle.
        target = oracle - (1.0 - threshold) * abs(oracle)
        reached = []
        for r in returns:
            hits = [i + 1 for i, v in enumerate(r) if v >= target]
            reached.append(hits[0] if hits else None)
        row["episodes_to_90pct_oracle"] = reached
        row["all_seeds_reach_90pct"] = all(x is not None for x in reached)
    return row


def _figure(rows, path, title):
    from vimpc.plotting.mbrl import learning_curves

    return str(
        learning_curves(
            {
                row["label"]: [
                    [first, *returns]
                    for first, returns in zip(
                        row["random_return"], row["returns_by_episode"], strict=True
                    )
                ]
                for row in rows
            },
            path,
            oracle={row["label"]: row["oracle_return"] for row in rows},
            title=title,
            first_episode=0,
        )
    )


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
    figure = _figure(rows, out_dir / "learning_curves.png", "cartpole_swingup")
    return {"rows": rows, "figures": [figure], "settings": list(settings)}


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
            _figure(task_rows, out_dir / f"{task}_learning_curves.png", task)
        )
        rows += task_rows
    return {"rows": rows, "figures": figures}


def quick_settings(name: str) -> dict[str, Any]:
    """The settings strings a reproduction uses (for docs and logs)."""
    return {
        "pets-cartpole": list(CARTPOLE_SETTINGS),
        "paets-locomotion": list(LOCOMOTION_FULL),
    }[name]


__all__ = ["paets_locomotion", "pets_cartpole", "run_one", "summarize"]
