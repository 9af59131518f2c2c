"""Tasks from the papers, by name (``TASKS``).

Each entry maps a name to a zero-argument factory, so that optional dependencies
(MuJoCo) are imported only when their task is made.
"""

from __future__ import annotations

from collections.abc import Callable

from vimpc.tasks.base import Planar, Task
from vimpc.tasks.cartpole import CartpoleSwingup
from vimpc.tasks.locomotion import Ant, HalfCheetah, Hopper, Walker2d
from vimpc.tasks.motion_planning import MotionPlanning2D
from vimpc.tasks.planar_nav import PlanarNav
from vimpc.tasks.pointmass import PointmassObstacles, PointmassWall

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
}


def make_task(name: str, **overrides) -> Task:
    """The task called ``name``, with dataclass fields overridden.

    Args:
        name: a key of ``TASKS``.
        **overrides: field values, e.g. ``episode_length=30``.

    Returns:
        The task.

    Raises:
        KeyError: for an unknown name; the message lists the valid ones.
    """
    if name not in TASKS:
        raise KeyError(
            f"unknown task {name!r}; valid tasks: {', '.join(sorted(TASKS))}"
        )
    return TASKS[name](**overrides)


__all__ = ["TASKS", "Planar", "Task", "make_task"]
