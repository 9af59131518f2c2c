"""Helpers shared by the reproductions of the SV-MPC paper (table 6, figs. 2 and 5).

Lambert et al., *Stein Variational Model Predictive Control*, CoRL 2020,
https://arxiv.org/abs/2011.07641.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from vimpc.planners import build_planner
from vimpc.tasks.base import Task
from vimpc.tuning import tuned_settings
from vimpc.types import Planner


def tuned_planner(
    task: Task, name: str, overrides: Mapping[str, Any] | None = None
) -> Planner:
    """Planner ``name`` tuned for ``task`` (:mod:`vimpc.tuning`), with ``overrides``.

    Args:
        task: the task (its horizon and action dimension shape the planner).
        name: a planner of the registry.
        overrides: settings on top of the tuned ones.

    Returns:
        The planner.
    """
    return build_planner(
        name,
        horizon=task.horizon,
        action_dim=task.action_dim,
        defaults=tuned_settings(task, name),
        overrides=dict(overrides or {}),
    )


def first_step_planner(
    task: Task, name: str, planner: Planner, overrides: Mapping[str, Any] | None = None
) -> Planner:
    """The planner of the first MPC step (table 3's warm start).

    A planner tuned with ``warmstart_iterations`` (SV-MPC) warm-starts itself and is
    returned as it is; any other gets, at the first step, as many iterations as
    SV-MPC's tuning for ``task`` gives its warm start.

    Args:
        task: the task.
        name: the planner's registry name.
        planner: ``tuned_planner(task, name, overrides)``, the planner of the steps
            after the first.
        overrides: the settings ``planner`` was built with.
    """
    if "warmstart_iterations" in tuned_settings(task, name):
        return planner
    count = tuned_settings(task, "svmpc")["warmstart_iterations"]
    return tuned_planner(task, name, {**(overrides or {}), "num_iterations": count})


def scalar_settings(settings: Mapping[str, Any]) -> dict[str, Any]:
    """The settings a result file records: those with a number, string or None value.

    Others (an optax optimiser) have no JSON form and are left out.
    """
    return {
        k: v
        for k, v in settings.items()
        if isinstance(v, int | float | str | bool) or v is None
    }


def trial_fields(
    episodes: Sequence[Any], trials: int, length: int, wall: float
) -> dict[str, Any]:
    """The row fields every MuJoCo reproduction reports of its host episodes.

    ``trials``, ``episode_length``, ``ms_per_step_median`` (over every step of every
    episode) and ``wall_s``.
    """
    return {
        "trials": int(trials),
        "episode_length": int(length),
        "ms_per_step_median": float(
            np.median(np.concatenate([ep.ms_per_step for ep in episodes]))
        ),
        "wall_s": float(wall),
    }


def trial_progress(label: str, trials: int, length: int) -> Callable[[int, int], None]:
    """A ``step_fn(trial, step)`` that counts and logs each finished trial."""
    from vimpc import progress

    def step_fn(trial: int, step: int) -> None:
        if step == length:
            progress.advance()
            progress.log(f"{label}: trial {trial + 1}/{trials} done")

    return step_fn
