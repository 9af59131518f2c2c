"""Resolve a ``MODULE:NAME`` reference to an object of a user's module.

MODULE is an importable module (``mypkg.tasks``) or a path to a ``.py`` file
(``examples/pendulum.py``); NAME is an attribute of it. Tasks
(:func:`vimpc.tasks.load_task`) and planner factories
(:func:`vimpc.planners.load_planner`) are named this way on the command line. Every
failure is a ``ValueError`` whose one-line message names the reference and the
problem.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any


def is_reference(spec: str) -> bool:
    """Whether ``spec`` is a ``MODULE:NAME`` reference rather than a registry name."""
    return ":" in spec


def one_line(err: BaseException) -> str:
    """``Type: first line of the message`` of an exception."""
    text = str(err).strip()
    first = text.splitlines()[0] if text else ""
    return f"{type(err).__name__}: {first}" if first else type(err).__name__


def _is_path(module: str) -> bool:
    return module.endswith(".py") or "/" in module or "\\" in module


def _import_file(path: Path) -> ModuleType:
    # One module per file, kept in sys.modules: loading the same file twice yields the
    # same functions, hence equal (and equally hashed) objects and no retrace.
    digest = hashlib.sha1(str(path).encode()).hexdigest()[:10]
    name = f"_vimpc_user_{path.stem}_{digest}"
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


def _defined_in(value: Any, mod: ModuleType) -> bool:
    # Functions imported from elsewhere (``from vimpc.distributions import mixture``)
    # are not offered as candidates; objects (tasks) are.
    return not inspect.isfunction(value) or value.__module__ == mod.__name__


def load_attribute(
    spec: str, kind: str, found: Callable[[Any], bool]
) -> tuple[str, Any]:
    """The attribute that a ``MODULE:NAME`` reference names.

    Args:
        spec: ``MODULE:NAME``; MODULE is an importable module or a ``.py`` path
            (relative to the working directory).
        kind: what is looked for (``"task"``, ``"planner"``), for the messages.
        found: whether a module attribute is of that kind (listed when NAME is
            missing).

    Returns:
        ``(NAME, the attribute)``.

    Raises:
        ValueError: a malformed reference, a missing file, a module that does not
            import (the import error's first line is in the message) or a missing
            NAME (the message lists the module's attributes of that kind).
    """
    module, _, attr = spec.rpartition(":")
    if not module or not attr:
        raise ValueError(f"{kind} reference {spec!r} must have the form MODULE:NAME")
    path = Path(module).expanduser().resolve() if _is_path(module) else None
    if path is not None and not path.is_file():
        raise ValueError(f"{kind} {spec!r}: no such file {module!r}")
    try:
        mod = importlib.import_module(module) if path is None else _import_file(path)
    except Exception as err:
        raise ValueError(
            f"{kind} {spec!r}: importing {module!r} failed: {one_line(err)}"
        ) from err
    if not hasattr(mod, attr):
        names = sorted(
            k
            for k, v in vars(mod).items()
            if not k.startswith("_") and _defined_in(v, mod) and found(v)
        )
        hint = f"; {kind}s there: {', '.join(names)}" if names else ""
        raise ValueError(f"{kind} {spec!r}: {module!r} has no name {attr!r}{hint}")
    return attr, getattr(mod, attr)
