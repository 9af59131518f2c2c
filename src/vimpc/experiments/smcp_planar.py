"""Reproduction ``smcp-planar``: SMC planning on ``planar_nav`` with and without SAC.

Piché et al. 2019 (https://arxiv.org/abs/1811.00353), sec. 3.4: SMC planning needs
a backward message ``V``; with ``V = 0`` the resampling after every depth keeps the
particles that made the most progress so far, which on a double integrator that
must brake before the obstacles and the goal is greedy. Here SAC
(:mod:`vimpc.rl.sac`) is trained on the task, and its policy and soft value become
SMC-SIR's proposal and backward message (``proposal=sac:DIR``, ``value=sac:DIR``,
:class:`vimpc.rl.saved_run.LoadedSAC`), with the task's own model. Rows, each over
the same closed-loop episodes (keys) of ``planar_nav`` (300 steps, table 2 of
Lambert et al. 2020):

* ``smc-sir-v0``: SMC-SIR with ``V = 0`` and its tuned settings
  (``TUNING["planar_nav"]["smc_sir"]``: 256 particles, the task's horizon 64,
  temperature 1 on the raw costs);
* ``smc-sir-v0-sac-temperature``: the same at SAC's temperature ``T = b / c``;
* ``smc-sir-sac``: the SAC policy as the proposal and its value as ``V``, at ``T``;
* ``sac``: SAC's deterministic policy alone.

Each row carries ``success_rate`` (final position within 1 of the goal and no
crash) with its Wilson interval, ``crash_rate``, ``mean_cost`` and, for the SAC
rows, the two-proportion p-value against ``smc-sir-v0``. The SAC run is
checkpointed after every episode in ``<out>/sac`` and resumed or reused by a later
call with the same settings. The task and the SAC settings are in
:data:`FULL` and :data:`QUICK`; docs/smcp.md has the measured table.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time
from typing import Any

import jax
import numpy as np

from vimpc import control, progress, stats
from vimpc.planners import build_planner
from vimpc.rl import checkpoint as ckpt
from vimpc.rl import sac
from vimpc.tasks import make_task
from vimpc.tuning import tuned_settings

TASK = "planar_nav"


@dataclasses.dataclass(frozen=True)
class Budget:
    """Settings of one ``smcp-planar`` run.

    Attributes:
        sac_steps: SAC's environment steps (its first 1000 uniformly random).
        episodes: closed-loop evaluation episodes per row.
        reward_scale: SAC's ``c`` (the task's costs are hundreds per step).
        task_overrides: task fields for training and every row.
    """

    sac_steps: int
    episodes: int
    reward_scale: float = 0.01
    task_overrides: tuple[tuple[str, Any], ...] = (("collision_cost", 2000.0),)


FULL = Budget(sac_steps=30000, episodes=20)
QUICK = Budget(sac_steps=30000, episodes=8)
ROWS = ("smc-sir-v0", "smc-sir-v0-sac-temperature", "smc-sir-sac", "sac")


def sac_config(budget: Budget) -> sac.SACLoopConfig:
    """The SAC run's settings."""
    return sac.SACLoopConfig(
        task=TASK,
        total_steps=budget.sac_steps,
        sac=sac.SACConfig(reward_scale=budget.reward_scale),
        task_overrides=tuple(sorted(budget.task_overrides)),
    )


def train_sac(budget: Budget, out: pathlib.Path, seed: int) -> None:
    """Train (or resume, or reuse) the SAC run of ``budget`` in ``out``."""
    config = sac_config(budget)
    resume = ckpt.exists(out)
    if resume:
        meta = json.loads((out / "config.json").read_text())
        # A run of other settings starts afresh; a finished one resumes to nothing.
        if meta.get("config") != json.loads(json.dumps(config.to_dict())):
            ckpt.remove(out)
            resume = False

    def show(event):
        if event["event"] == "episode":
            progress.log(
                f"sac episode {event['episode']} steps {event['total_steps']} "
                f"return {event['return']:.0f}"
            )

    sac.train(
        jax.random.key(seed),
        config,
        out_dir=out,
        resume=resume,
        progress_fn=show,
        extra_config={"seed": seed},
    )


def episode_row(label: str, result: control.EpisodeResult, task: Any) -> dict[str, Any]:
    """One row of closed-loop ``planar_nav`` episodes (the metrics of the docstring)."""
    success = np.asarray(result.success, bool)
    crashed = np.asarray(jax.vmap(task.crashed)(result.states), bool)
    costs = np.asarray(result.costs, np.float64).sum(axis=1)
    k, n = int(success.sum()), int(success.size)
    return {
        "label": label,
        "success_rate": k / n,
        "successes": k,
        "trials": n,
        "success_ci95": list(stats.wilson_interval(k, n)),
        "crash_rate": float(crashed.mean()),
        "mean_cost": float(costs.mean()),
        "final_distance": float(
            np.mean(
                np.linalg.norm(
                    np.asarray(result.states)[:, -1, :2] - np.asarray(task.goal), axis=1
                )
            )
        ),
    }


def evaluate_rows(
    key: Any,
    controllers: dict[str, tuple[control.Controller, Any]],
    task: Any,
    episodes: int,
    *,
    compared: tuple[str, ...],
) -> list[dict[str, Any]]:
    """One :func:`episode_row` per ``label -> (controller, model)``, the same keys.

    The rows named in ``compared`` get ``p_value_vs_smc_sir_v0``, the two-proportion
    test of their successes against the first row's (``smc-sir-v0``).
    """
    rows = []
    for label, (controller, model) in controllers.items():
        result = control.run_episodes(
            key, controller, num_episodes=episodes, model=model
        )
        rows.append(episode_row(label, result, task))
        progress.advance()
    base = rows[0]
    for row in rows:
        if row["label"] in compared:
            row["p_value_vs_smc_sir_v0"] = stats.two_proportion_test(
                row["successes"], row["trials"], base["successes"], base["trials"]
            )
    return rows


def run(*, quick: bool, out_dir: pathlib.Path, seed: int) -> dict[str, Any]:
    """``vimpc reproduce smcp-planar``: rows :data:`ROWS`; see the module docstring.

    Args:
        quick: :data:`QUICK` (fewer evaluation episodes) instead of :data:`FULL`.
        out_dir: where the SAC run and ``results.json`` go.
        seed: seed of the SAC run and of the evaluation episodes.

    Returns:
        ``{"rows": [...], "figures": [], "settings": {...}}``.
    """
    import vimpc

    budget = QUICK if quick else FULL
    out_dir = pathlib.Path(out_dir)
    sac_dir = out_dir / "sac"
    progress.set_total(len(ROWS) + 1)
    start = time.perf_counter()
    train_sac(budget, sac_dir, seed)
    progress.advance()
    loaded = vimpc.load(sac_dir)
    task = make_task(TASK, **dict(budget.task_overrides))
    temperature = loaded.config.sac.entropy_weight / budget.reward_scale
    tuned = tuned_settings(TASK, "smc_sir")
    horizon = int(tuned.pop("horizon", task.horizon))

    def planner(**overrides):
        return build_planner(
            "smc_sir",
            horizon=horizon,
            action_dim=task.action_dim,
            defaults=tuned,
            overrides=overrides,
        )

    controllers = {
        "smc-sir-v0": (control.make_controller(planner(), task), None),
        "smc-sir-v0-sac-temperature": (
            control.make_controller(planner(temperature=temperature), task),
            None,
        ),
        "smc-sir-sac": (
            control.make_controller(
                planner(
                    temperature=temperature,
                    proposal=loaded.proposal(),
                    value=loaded.smc_value(temperature),
                ),
                task,
            ),
            None,
        ),
        "sac": (loaded.controller(deterministic=True), loaded.policy),
    }
    key = jax.random.key(seed + 1)  # the same episodes (keys) for every row
    rows = evaluate_rows(
        key,
        {label: controllers[label] for label in ROWS},
        task,
        budget.episodes,
        compared=ROWS[2:],
    )
    metrics = loaded.metrics
    sac_returns = (
        metrics["eval_return"][metrics["kind"] == "sac"]
        if "eval_return" in metrics
        else np.zeros((0,))
    )
    settings = {
        "task": TASK,
        "task_overrides": dict(budget.task_overrides),
        "sac_steps": budget.sac_steps,
        "reward_scale": budget.reward_scale,
        "temperature": temperature,
        "episodes": budget.episodes,
        "smc_sir": {**tuned, "horizon": horizon},
        "sac_last_eval_returns": [float(x) for x in sac_returns[-5:]],
        "wall_s": time.perf_counter() - start,
    }
    from vimpc.io import write_json

    write_json(out_dir / "results.json", {"rows": rows, "settings": settings})
    return {"rows": rows, "figures": [], "settings": settings}
