"""Resolve a ``MODULE:NAME`` task reference to a :class:`Task`.

MODULE is an importable module (``mypkg.tasks``) or a path to a ``.py`` file
(``examples/pendulum.py``); NAME is a task object in it or a function (or task
class) that returns one when called without arguments. Every failure is a
``ValueError`` whose one-line message names the reference and the problem.
"""

from __future__ import annotations

from vimpc._loading import is_reference, load_attribute, one_line
from vimpc.tasks.base import Task

__all__ = ["is_reference", "load_task"]


def load_task(spec: str) -> Task:
    """The task that a ``MODULE:NAME`` reference names.

    Args:
        spec: ``MODULE:NAME``; MODULE is an importable module or a ``.py`` path
            (relative to the working directory), NAME a :class:`Task` or a callable
            that returns one when called without arguments.

    Returns:
        The task.

    Raises:
        ValueError: a malformed reference, a module that does not import (the
            import error's first line is in the message), a missing NAME, or a
            NAME that is not (and does not return) a task.
    """
    attr, obj = load_attribute(spec, "task", lambda v: isinstance(v, Task))
    if isinstance(obj, Task):
        return obj
    if not callable(obj):
        raise ValueError(
            f"task {spec!r}: {attr!r} is a {type(obj).__name__}, not a Task or a "
            "function returning one"
        )
    try:
        task = obj()
    except Exception as err:
        raise ValueError(
            f"task {spec!r}: calling {attr}() failed: {one_line(err)}"
        ) from err
    if not isinstance(task, Task):
        raise ValueError(
            f"task {spec!r}: {attr}() returned a {type(task).__name__}, not a Task"
        )
    return task
