"""Helpers shared by the reproductions of the SV-MPC paper (table 6, figs. 2 and 5).

Lambert et al., *Stein Variational Model Predictive Control*, CoRL 2020,
https://arxiv.org/abs/2011.07641.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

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


def scalar_settings(settings: Mapping[str, Any]) -> dict[str, Any]:
    """The settings a result file records: those with a number, string or None value.

    Others (an optax optimiser) have no JSON form and are left out.
    """
    return {
        k: v
        for k, v in settings.items()
        if isinstance(v, int | float | str | bool) or v is None
    }
