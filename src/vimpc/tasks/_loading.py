"""Resolve a ``MODULE:NAME`` task reference to a :class:`Task`.

MODULE is an importable module (``mypkg.tasks``) or a path to a ``.py`` file
(``examples/pendulum.py``); NAME is a task object in it or a function (or task
class) that returns one when called without arguments. Every failure is a
``ValueError`` whose one-line message names the reference and the problem.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

from vimpc.tasks.base import Task


def is_reference(spec: str) -> bool:
    """Whether ``spec`` is a ``MODULE:NAME`` reference rather than a registry name."""
    return ":" in spec


def _one_line(err: BaseException) -> str:
    text = str(err).strip()
    first = text.splitlines()[0] if text else ""
    return f"{type(err).__name__}: {first}" if first else type(err).__name__


def _is_path(module: str) -> bool:
    return module.endswith(".py") or "/" in module or "\\" in module


def _import_file(path: Path) -> ModuleType:
    # One module per file, kept in sys.modules: loading the same file twice yields the
    # same functions, hence equal (and equally hashed) tasks and no retrace.
    digest = hashlib.sha1(str(path).encode()).hexdigest()[:10]
    name = f"_vimpc_user_task_{path.stem}_{digest}"
    if name in sys.modules:
        return sys.modules[name]
    loader_spec = importlib.util.spec_from_file_location(name, path)
    if loader_spec is None or loader_spec.loader is None:
        raise ImportError(f"cannot import {str(path)!r} as Python")
    mod = importlib.util.module_from_spec(loader_spec)
    sys.modules[name] = mod
    try:
        loader_spec.loader.exec_module(mod)
    except BaseException:
        del sys.modules[name]
        raise
    return mod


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
    module, _, attr = spec.rpartition(":")
    if not module or not attr:
        raise ValueError(f"task reference {spec!r} must have the form MODULE:NAME")
    path = Path(module).expanduser().resolve() if _is_path(module) else None
    if path is not None and not path.is_file():
        raise ValueError(f"task {spec!r}: no such file {module!r}")
    try:
        mod = importlib.import_module(module) if path is None else _import_file(path)
    except Exception as err:
        raise ValueError(
            f"task {spec!r}: importing {module!r} failed: {_one_line(err)}"
        ) from err
    if not hasattr(mod, attr):
        found = sorted(k for k, v in vars(mod).items() if isinstance(v, Task))
        hint = f"; tasks there: {', '.join(found)}" if found else ""
        raise ValueError(f"task {spec!r}: {module!r} has no name {attr!r}{hint}")
    obj = getattr(mod, attr)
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
            f"task {spec!r}: calling {attr}() failed: {_one_line(err)}"
        ) from err
    if not isinstance(task, Task):
        raise ValueError(
            f"task {spec!r}: {attr}() returned a {type(task).__name__}, not a Task"
        )
    return task
