"""Tasks by name (``TASKS``), the public task API and ``MODULE:NAME`` references.

Each registry entry maps a name to a factory of keyword field overrides, so that
optional dependencies (MuJoCo) are imported only when their task is made. New
problems are written with :func:`task_from_functions` and either registered with
:func:`register_task` or named as ``MODULE:NAME`` wherever a task name is taken
(:func:`make_task`, ``vimpc run --task``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from vimpc.tasks._loading import is_reference, load_task
from vimpc.tasks.arm import Arm7Reach
from vimpc.tasks.base import Planar, Task
from vimpc.tasks.cartpole import CartpoleSwingup
from vimpc.tasks.functional import FunctionTask, task_from_functions
from vimpc.tasks.locomotion import Ant, HalfCheetah, Hopper, Walker2d
from vimpc.tasks.motion_planning import MotionPlanning2D
from vimpc.tasks.planar_nav import PlanarNav
from vimpc.tasks.pointmass import PointmassObstacles, PointmassWall
from vimpc.tasks.stochastic_halfcheetah import StochasticHalfCheetah

TASKS: dict[str, Callable[..., Task]] = {
    "pointmass_obstacles": PointmassObstacles,
    "pointmass_wall": PointmassWall,
    "planar_nav": PlanarNav,
    "motion_planning_2d": MotionPlanning2D,
    "cartpole_swingup": CartpoleSwingup,
    "halfcheetah": HalfCheetah,
    "ant": Ant,
    "hopper": Hopper,
    "walker2d": Walker2d,
    "arm7_reach": Arm7Reach,
    "stochastic_halfcheetah": StochasticHalfCheetah,
}


def _replacer(task: Task) -> Callable[..., Task]:
    def factory(**overrides) -> Task:
        return dataclasses.replace(task, **overrides) if overrides else task

    return factory


def register_task(
    name: str, task: Task | Callable[..., Task], *, overwrite: bool = False
) -> None:
    """Add a task to ``TASKS``, so that ``make_task(name)`` and ``--task name`` work.

    Args:
        name: the registry name (non-empty, without ``:``).
        task: a task object (field overrides then go through
            ``dataclasses.replace``) or a factory that takes field overrides as
            keyword arguments and returns a task (a task class is one).
        overwrite: replace an existing entry instead of raising.

    Raises:
        ValueError: a bad name, a name already registered (without ``overwrite``),
            or something that is neither a task nor callable.
    """
    if not isinstance(name, str) or not name or ":" in name:
        raise ValueError(
            f"task name must be a non-empty string without ':', got {name!r}"
        )
    if name in TASKS and not overwrite:
        raise ValueError(
            f"task {name!r} is already registered; pass overwrite=True to replace it"
        )
    if isinstance(task, Task):
        TASKS[name] = _replacer(task)
    elif callable(task):
        TASKS[name] = task
    else:
        raise ValueError(
            f"register_task({name!r}, ...) needs a Task or a function returning one, "
            f"got {type(task).__name__}"
        )


def make_task(name: str, **overrides) -> Task:
    """The task called ``name`` (or referenced as ``MODULE:NAME``), fields overridden.

    Args:
        name: a key of ``TASKS``, ``MODULE:NAME`` where MODULE is an importable
            module or a ``.py`` path and NAME a task or a function returning one, or
            ``gym:ID`` for the gymnasium environment ID
            (:mod:`vimpc.tasks.gym_env`).
        **overrides: field values, e.g. ``episode_length=30``.

    Returns:
        The task.

    Raises:
        KeyError: for an unknown name; the message lists the valid ones.
        ValueError: a ``MODULE:NAME`` reference that does not resolve to a task, or
            a ``gym:ID`` whose environment cannot be made.
        TypeError: an override that is not a field of the task.
    """
    if name.startswith("gym:"):
        # Imported here: gymnasium is an extra, needed only for these tasks.
        from vimpc.tasks.gym_env import make_gym_task

        return make_gym_task(name[len("gym:") :], **overrides)
    if is_reference(name):
        return _replacer(load_task(name))(**overrides)
    if name not in TASKS:
        raise KeyError(
            f"unknown task {name!r}; valid tasks: {', '.join(sorted(TASKS))} "
            "(or MODULE:NAME)"
        )
    return TASKS[name](**overrides)


__all__ = [
    "TASKS",
    "FunctionTask",
    "Planar",
    "Task",
    "load_task",
    "make_task",
    "register_task",
    "task_from_functions",
]
