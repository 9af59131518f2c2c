"""``vimpc describe NAME``: the settings of a planner, task, reproduction or bench case.

Everything is read from the code: a setting's type and default from the signature of
the factory (or the task's dataclass fields) and its meaning from the Google
docstring (``Args:`` of a function, ``Attributes:`` of a task class and its bases).
Tuned settings come from :mod:`vimpc.tuning`.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import inspect
import math
import re
from collections.abc import Callable
from typing import Any

KINDS = ("planner", "task", "reproduction", "bench")
_PLURAL = {
    "planner": "planners",
    "task": "tasks",
    "reproduction": "reproductions",
    "bench": "bench cases",
}

_SECTION = re.compile(r"^(\s*)(\w+):\s*$")
# ``name (type): text``, or ``a, b: text`` for several names with one meaning.
_ENTRY = re.compile(r"^(\s*)\*{0,2}(\w+(?:,\s*\w+)*)\s*(?:\([^)]*\))?:\s*(.*)$")
_ROLE = re.compile(r":\w+:`~?([^`<]*?)\s*(?:<[^>]*>)?`")

# The command-line flag of a reproduction's or bench case's setting.
_FLAGS = {
    "quick": "--quick",
    "seed": "--seed",
    "out_dir": "--out",
    "repeats": "--repeats",
}


def _plain(text: str) -> str:
    # One line of plain text: roles and literal quotes of reST dropped.
    text = _ROLE.sub(r"\1", text).replace("``", "")
    return " ".join(text.split())


def docstring_section(obj: Any, section: str = "Args") -> dict[str, str]:
    """The entries of one section of a Google docstring, one line each.

    Args:
        obj: a function, class or ``functools.partial`` (its function is read).
        section: the section title, ``"Args"`` or ``"Attributes"``.

    Returns:
        ``{name: meaning}`` in the docstring's order (empty without the section).
    """
    if isinstance(obj, functools.partial):
        obj = obj.func
    doc = inspect.getdoc(obj) or ""
    entries: dict[str, list[str]] = {}
    header: int | None = None
    entry_indent: int | None = None
    current: list[str] = []
    for line in doc.splitlines():
        if header is None:
            match = _SECTION.match(line)
            if match and match.group(2) == section:
                header = len(match.group(1))
            continue
        if not line.strip():
            continue
        indent = len(line) - len(line.lstrip())
        if indent <= header:
            break
        match = _ENTRY.match(line)
        if match and (entry_indent is None or indent == entry_indent):
            entry_indent = indent
            # Names sharing an entry share its list of lines.
            current = [match.group(3)]
            for entry_name in match.group(2).split(","):
                entries[entry_name.strip()] = current
        else:
            current.append(line.strip())
    return {name: _plain(" ".join(parts)) for name, parts in entries.items()}


def summary(obj: Any) -> str:
    """The first line of ``obj``'s docstring (a partial's own, else its function's)."""
    if isinstance(obj, functools.partial):
        own = obj.__dict__.get("__doc__")
        doc = inspect.cleandoc(own) if own else inspect.getdoc(obj.func)
    else:
        doc = inspect.getdoc(obj)
    return _plain((doc or "").strip().split("\n\n")[0])


def jsonable(value: Any) -> Any:
    """A JSON-safe rendering of a default or a tuned value (no NaN, no objects)."""
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else str(value)
    if isinstance(value, tuple | list) and not hasattr(value, "_fields"):
        return [jsonable(v) for v in value]
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if inspect.isfunction(value) or inspect.isclass(value):
        return f"{value.__module__}.{value.__qualname__}"
    return f"<{type(value).__name__}>"


def _type_name(annotation: Any) -> str:
    if annotation is inspect.Parameter.empty:
        return ""
    if isinstance(annotation, str):
        return annotation
    return inspect.formatannotation(annotation)


def _where(obj: Any) -> str:
    if isinstance(obj, functools.partial):
        keywords = ", ".join(f"{k}={v!r}" for k, v in obj.keywords.items())
        return f"functools.partial({_where(obj.func)}, {keywords})"
    return f"{obj.__module__}.{obj.__qualname__}"


def signature_settings(
    fn: Callable[..., Any], *, skip: tuple[str, ...] = ()
) -> list[dict[str, Any]]:
    """Every keyword setting of ``fn``: name, type, default, required and meaning.

    Args:
        fn: a function or ``functools.partial``.
        skip: parameter names to leave out.

    Returns:
        One dict per parameter, in signature order.
    """
    meanings = docstring_section(fn, "Args")
    rows = []
    for param in inspect.signature(fn).parameters.values():
        if param.name in skip or param.kind in (
            param.VAR_POSITIONAL,
            param.VAR_KEYWORD,
        ):
            continue
        required = param.default is inspect.Parameter.empty
        rows.append(
            {
                "name": param.name,
                "type": _type_name(param.annotation),
                "default": None if required else jsonable(param.default),
                "required": required,
                "meaning": meanings.get(param.name, ""),
            }
        )
    return rows


def dataclass_settings(obj: Any) -> list[dict[str, Any]]:
    """Every field of a dataclass (or instance): name, type, default, settable, meaning.

    Args:
        obj: a dataclass or an instance of one (a task); for an instance the
            default is the instance's value.

    Returns:
        One dict per field, in definition order; ``settable`` is whether the field
        is an ``__init__`` argument, and the meaning comes from the ``Attributes``
        sections of the class and its bases.
    """
    cls = obj if isinstance(obj, type) else type(obj)
    meanings: dict[str, str] = {}
    for base in reversed(cls.__mro__):
        meanings.update(docstring_section(base, "Attributes"))
    rows = []
    for field in dataclasses.fields(obj):
        if obj is cls:
            value = field.default
            if field.default_factory is not dataclasses.MISSING:
                value = field.default_factory()
        else:
            value = getattr(obj, field.name)
        rows.append(
            {
                "name": field.name,
                "type": _type_name(field.type),
                "default": None if value is dataclasses.MISSING else jsonable(value),
                "settable": field.init,
                "meaning": meanings.get(field.name, ""),
            }
        )
    return rows


def describe_planner(name: str) -> dict[str, Any]:
    """The settings of registered planner ``name`` and the tasks tuned for it."""
    from vimpc.planners import get_factory
    from vimpc.tuning import tuned_tasks

    factory = get_factory(name)
    return {
        "kind": "planner",
        "name": name,
        "summary": summary(factory),
        "factory": _where(factory),
        "settings": signature_settings(factory),
        "tuned_tasks": list(tuned_tasks(name)),
    }


def describe_task(name: str) -> dict[str, Any]:
    """The fields of task ``name`` (or ``MODULE:NAME``) and its tuned planners."""
    from vimpc.tasks import make_task
    from vimpc.tuning import tuned_planners, tuned_settings

    task = make_task(name)
    return {
        "kind": "task",
        "name": name,
        "task_name": task.name,
        "summary": summary(type(task)),
        "class": _where(type(task)),
        "state_dim": int(task.state_dim),
        "action_dim": int(task.action_dim),
        "is_jax": bool(task.is_jax),
        "fields": dataclass_settings(task),
        "tuning": {
            planner: jsonable(tuned_settings(task, planner))
            for planner in tuned_planners(task)
        },
    }


def _load(reference: str) -> Callable[..., Any]:
    module, func = reference.split(":")
    return getattr(importlib.import_module(module), func)


def _with_flags(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{**row, "flag": _FLAGS.get(row["name"])} for row in rows]


def describe_reproduction(name: str) -> dict[str, Any]:
    """The run function of reproduction ``name`` and its settings."""
    from vimpc.experiments.reproduce import REPRODUCTIONS

    run = _load(REPRODUCTIONS[name])
    return {
        "kind": "reproduction",
        "name": name,
        "summary": summary(run),
        "function": REPRODUCTIONS[name],
        "settings": _with_flags(signature_settings(run)),
    }


def describe_bench(name: str) -> dict[str, Any]:
    """Bench case ``name``: what it times and the settings of ``vimpc bench``."""
    from vimpc.experiments.bench import CASES, run_case

    case = _load(CASES[name])
    return {
        "kind": "bench",
        "name": name,
        "summary": summary(case),
        "function": CASES[name],
        "settings": _with_flags(signature_settings(run_case, skip=("name",))),
    }


def names() -> dict[str, list[str]]:
    """Every describable name, by kind."""
    from vimpc.experiments.bench import CASES
    from vimpc.experiments.reproduce import REPRODUCTIONS
    from vimpc.planners import PLANNERS
    from vimpc.tasks import TASKS

    return {
        "planner": sorted(PLANNERS),
        "task": sorted(TASKS),
        "reproduction": sorted(REPRODUCTIONS),
        "bench": sorted(CASES),
    }


_DESCRIBE = {
    "planner": describe_planner,
    "task": describe_task,
    "reproduction": describe_reproduction,
    "bench": describe_bench,
}


def describe(name: str, kind: str | None = None) -> dict[str, Any]:
    """The description of ``name``: a planner, task, reproduction or bench case.

    Args:
        name: a registered name, or a reference ``MODULE:NAME`` to a task or a
            planner factory.
        kind: one of ``KINDS`` when a name is registered under several.

    Returns:
        A JSON-safe dict with ``kind``, ``name``, ``summary`` and the settings
        (``settings`` or, for a task, ``fields`` and ``tuning``).

    Raises:
        KeyError: an unknown name or kind (the message lists the valid ones).
        ValueError: a name registered under several kinds without ``kind``, or a
            ``MODULE:NAME`` reference that does not resolve to a task or planner.
    """
    if kind is not None and kind not in KINDS:
        raise KeyError(f"unknown kind {kind!r}; valid: {', '.join(KINDS)}")
    if ":" in name and kind in (None, "planner"):
        from vimpc.planners import load_planner

        try:
            load_planner(name)
        except ValueError:
            if kind == "planner":
                raise
        else:
            return describe_planner(name)
    if ":" in name and kind in (None, "task"):
        return describe_task(name)
    by_kind = names()
    matches = [k for k in KINDS if name in by_kind[k] and kind in (None, k)]
    if not matches:
        kinds = [kind] if kind else list(KINDS)
        valid = "; ".join(
            f"{_PLURAL[k]}: {', '.join(by_kind[k]) or '(none)'}" for k in kinds
        )
        raise KeyError(f"unknown name {name!r}; valid {valid}")
    if len(matches) > 1:
        raise ValueError(
            f"{name!r} is a {' and a '.join(matches)}; pass --kind "
            + " or --kind ".join(matches)
        )
    return _DESCRIBE[matches[0]](name)


def _table(rows: list[dict[str, Any]], columns: tuple[str, ...]) -> list[str]:
    def cell(row: dict[str, Any], column: str) -> str:
        if column == "default" and row.get("required"):
            return "(required)"
        value = row.get(column)
        if column == "default":
            text = repr(value) if isinstance(value, str) else str(value)
            # Long values (an obstacle list) are cut here; --json has them whole.
            return text if len(text) <= 40 else text[:37] + "..."
        return "" if value is None else str(value)

    cells = [[cell(row, c) for c in columns] for row in rows]
    # A wide cell spills over rather than widen its column for every row.
    widths = [
        min(max([len(c)] + [len(r[i]) for r in cells]), 24)
        for i, c in enumerate(columns)
    ]
    lines = []
    for row in [list(columns), *cells]:
        parts = [text.ljust(width) for text, width in zip(row, widths, strict=True)]
        lines.append("  " + "  ".join(parts).rstrip())
    return lines


def format_text(description: dict[str, Any]) -> str:
    """The terminal rendering of a description (``vimpc describe`` without --json)."""
    kind, name = description["kind"], description["name"]
    lines = [f"{kind} {name}: {description['summary']}"]
    if kind == "planner":
        lines.append(f"factory: {description['factory']}")
        lines += _table(description["settings"], ("name", "type", "default", "meaning"))
        tuned = description["tuned_tasks"]
        lines.append(f"tuned for tasks (vimpc.tuning): {', '.join(tuned) or '(none)'}")
    elif kind == "task":
        lines.append(
            f"class: {description['class']} (state_dim {description['state_dim']}, "
            f"action_dim {description['action_dim']}, "
            f"{'JAX' if description['is_jax'] else 'simulator'}); "
            "set fields with --set task.<field>=value"
        )
        settable = [f for f in description["fields"] if f["settable"]]
        lines += _table(settable, ("name", "type", "default", "meaning"))
        tuning = description["tuning"]
        if tuning:
            lines.append("tuned planners (vimpc.tuning):")
            for planner, settings in tuning.items():
                items = ", ".join(f"{k}={v!r}" for k, v in settings.items())
                lines.append(f"  {planner}: {items or '(plain defaults)'}")
        else:
            lines.append("tuned planners (vimpc.tuning): (none, plain defaults)")
    else:
        lines.append(f"function: {description['function']}")
        lines += _table(
            description["settings"], ("name", "flag", "type", "default", "meaning")
        )
    return "\n".join(lines)
