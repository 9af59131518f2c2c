"""Typed ``--set KEY=VALUE`` settings: each value checked against its declared type.

The types are the annotations that :mod:`vimpc.describe` reads from a planner
factory's signature and a task's (or a config's) dataclass fields, as text (``int``,
``float | None``, ``tuple[float, float]``). :func:`check_value` reads that text and
accepts a value of the type, converting where nothing is lost (an ``int`` where a
``float`` is declared becomes a float, a tuple's items likewise), so that a bad value
is refused before any work, in one line that names the key, the value and the type.

A name that the text cannot give (a class such as ``Proposal``) accepts no value but
``None`` where the union allows it; ``Any`` accepts every value.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping
from typing import Any

from vimpc.io import parse_value

_LITERAL = re.compile(r"^Literal\[(.*)\]$")
_TUPLE = re.compile(r"^tuple\[(.*)\]$")
# Text that is read as a float although Python's literal_eval does not read it.
_INFINITIES = {"inf": math.inf, "+inf": math.inf, "-inf": -math.inf}


class SettingError(ValueError):
    """A ``--set`` item with an unknown key or a value of the wrong type."""


class _MismatchError(Exception):
    pass


def _split_top(text: str, sep: str) -> list[str]:
    # Split at ``sep`` outside brackets: "tuple[int, int] | None" -> two parts.
    parts, depth, start = [], 0, 0
    for index, char in enumerate(text):
        if char in "[(":
            depth += 1
        elif char in "])":
            depth -= 1
        elif char == sep and depth == 0:
            parts.append(text[start:index])
            start = index + 1
    parts.append(text[start:])
    return [part.strip() for part in parts]


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _check_one(value: Any, kind: str) -> Any:
    """``value`` as type ``kind`` (one alternative of a union); _MismatchError if not."""
    if kind in ("Any", "object", ""):
        return value
    if kind == "None":
        if value is None:
            return None
        raise _MismatchError
    if kind == "bool":
        if isinstance(value, bool):
            return value
        raise _MismatchError
    if kind == "int":
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise _MismatchError
    if kind == "float":
        if isinstance(value, str) and value.strip().lower() in _INFINITIES:
            return _INFINITIES[value.strip().lower()]
        if _number(value) and not math.isnan(value):
            return float(value)
        raise _MismatchError
    if kind == "str":
        if isinstance(value, str):
            return value
        raise _MismatchError
    if kind in ("Array", "ArrayLike"):
        # A number or a (nested) tuple of numbers: what jnp.asarray makes an array of.
        if _number(value):
            return float(value) if isinstance(value, float) else value
        if isinstance(value, tuple) and value:
            return tuple(_check_one(item, "Array") for item in value)
        raise _MismatchError
    match = _LITERAL.match(kind)
    if match:
        allowed = [parse_value(item) for item in _split_top(match.group(1), ",")]
        if any(value == item and type(value) is type(item) for item in allowed):
            return value
        raise _MismatchError
    if kind == "tuple":
        if isinstance(value, tuple):
            return value
        raise _MismatchError
    match = _TUPLE.match(kind)
    if match:
        if not isinstance(value, tuple):
            raise _MismatchError
        items = _split_top(match.group(1), ",")
        if len(items) == 2 and items[1] == "...":
            return tuple(_check_one(item, items[0]) for item in value)
        if len(items) != len(value):
            raise _MismatchError
        return tuple(
            _check_one(item, item_kind)
            for item, item_kind in zip(value, items, strict=True)
        )
    # A class (Proposal, Callable[...]): no text names one.
    raise _MismatchError


def check_value(value: Any, type_text: str) -> Any:
    """``value`` checked against the annotation text ``type_text``.

    Args:
        value: a value as :func:`vimpc.io.parse_value` reads it.
        type_text: an annotation as text, e.g. ``"int"``, ``"float | None"``,
            ``"tuple[float, ...]"``, ``"Literal['ts1', 'tsinf']"``; empty or ``Any``
            accepts everything.

    Returns:
        The value, with ints made floats where a float is declared (also inside
        tuples) and ``"inf"``/``"-inf"`` read as floats there.

    Raises:
        ValueError: the value is not of the type (NaN is no float here).
    """
    for kind in _split_top(type_text, "|"):
        try:
            return _check_one(value, kind)
        except _MismatchError:
            continue
    raise ValueError(f"expected {type_text}")


def _type_of(value: Any) -> str:
    if value is None:
        return "None"
    if (isinstance(value, float) and math.isnan(value)) or (
        isinstance(value, str) and value.strip().lower() == "nan"
    ):
        return "nan"
    if isinstance(value, tuple):
        kinds = [_type_of(item) for item in value[:4]]
        return f"tuple[{', '.join(kinds + ['...'] * (len(value) > 4))}]"
    return type(value).__name__


def item_error(key: str, text: str, message: str) -> SettingError:
    """The error of one ``--set`` item, naming its key and value text.

    Args:
        key: the key as given.
        text: the value's text as given.
        message: what is wrong, e.g. ``"expected int, got str"``.

    Returns:
        The error (to raise).
    """
    return SettingError(f"--set {key}={text.strip()!r}: {message}")


def check_item(key: str, text: str, value: Any, type_text: str) -> Any:
    """:func:`check_value` of one ``--set`` item, or a :class:`SettingError` naming it.

    Args:
        key: the key as given.
        text: the value's text as given.
        value: the parsed value.
        type_text: the declared type.

    Returns:
        The checked value.

    Raises:
        SettingError: ``--set KEY='TEXT': expected TYPE, got KIND``.
    """
    try:
        return check_value(value, type_text)
    except ValueError:
        raise item_error(
            key, text, f"expected {type_text}, got {_type_of(value)}"
        ) from None


def split_item(item: str) -> tuple[str, str]:
    """``(key, value text)`` of ``key=value`` (split at the first ``=``).

    Raises:
        SettingError: no ``=`` or an empty key.
    """
    key, sep, text = item.partition("=")
    if not sep or not key.strip():
        raise SettingError(f"--set expected key=value, got {item!r}")
    return key.strip(), text


def parse_items(items: Iterable[str] | None) -> dict[str, tuple[str, Any]]:
    """``{key: (value text, value)}`` of ``--set`` items (a repeated key: the last).

    Raises:
        SettingError: an item without ``=`` or with an empty key.
    """
    out: dict[str, tuple[str, Any]] = {}
    for item in items or ():
        key, text = split_item(item)
        out[key] = (text, parse_value(text))
    return out


def _valid(names: Iterable[str]) -> str:
    return ", ".join(sorted(names)) or "(none)"


def planner_rows(planner: str) -> dict[str, dict[str, Any]]:
    """The settable settings of a planner, by name (from :mod:`vimpc.describe`).

    ``action_dim`` is left out: it is the task's.
    """
    from vimpc import describe

    rows = describe.describe_planner(planner)["settings"]
    return {row["name"]: row for row in rows if row["name"] != "action_dim"}


def task_rows(task: Any) -> dict[str, dict[str, Any]]:
    """The settable fields of a task object or class, by name (:mod:`vimpc.describe`)."""
    from vimpc import describe

    return {
        row["name"]: row for row in describe.dataclass_settings(task) if row["settable"]
    }


def task_fields_of(task_spec: str) -> Any:
    """What a task's settable fields are read from: the default task, or its class.

    A ``gym:ID`` task may be valid only with the user's fields (``task.cost_fn``),
    so its fields are read from :class:`~vimpc.tasks.gym_env.GymTask`.

    Raises:
        KeyError: an unknown task name.
        ValueError: a reference that does not resolve to a task.
    """
    if task_spec.startswith("gym:"):
        from vimpc.tasks.gym_env import GymTask

        return GymTask
    from vimpc.tasks import make_task

    return make_task(task_spec)


def check_task_item(
    task_name: str,
    rows: Mapping[str, Mapping[str, Any]],
    key: str,
    text: str,
    value: Any,
) -> Any:
    """Check ``task.<field>=value`` against the task's fields.

    Args:
        task_name: the task's name (in the messages).
        rows: :func:`task_rows` of it.
        key: the key as given, ``task.<field>``.
        text: the value's text.
        value: the parsed value.

    Returns:
        The checked value.

    Raises:
        SettingError: an unknown field (the settable ones are listed) or a value of
            the wrong type.
    """
    field = key[len("task.") :]
    if field not in rows:
        raise SettingError(
            f"--set {key}: task {task_name!r} has no field {field!r}; "
            f"fields: {_valid(rows)}"
        )
    if field == "episode_length" or field == "horizon":
        checked = check_item(key, text, value, "int")
        if checked < 1:
            raise item_error(key, text, "must be >= 1")
        return checked
    return check_item(key, text, value, rows[field]["type"])


def check_planner_item(
    planner: str,
    rows: Mapping[str, Mapping[str, Any]],
    key: str,
    text: str,
    value: Any,
) -> tuple[str, Any]:
    """Check a planner setting, ``name=value`` or ``planner.name=value``.

    Args:
        planner: the planner's name (in the messages).
        rows: :func:`planner_rows` of it.
        key: the key as given.
        text: the value's text.
        value: the parsed value.

    Returns:
        ``(name, checked value)``, the name without ``planner.``.

    Raises:
        SettingError: an unknown setting (the valid ones are listed) or a value of
            the wrong type.
    """
    name = key[len("planner.") :] if key.startswith("planner.") else key
    if name == "action_dim":
        raise SettingError(
            f"--set {key}: action_dim is the task's action dimension, not a setting"
        )
    if name not in rows:
        raise SettingError(
            f"--set {key}: planner {planner!r} has no setting {name!r}; "
            f"valid: {_valid(rows)}"
        )
    return name, check_item(key, text, value, rows[name]["type"])


def check_run_settings(
    task_name: str, task: Any, planner: str, items: Mapping[str, tuple[str, Any]]
) -> dict[str, Any]:
    """The settings of ``vimpc run``/``plan``, every key and type checked.

    Args:
        task_name: the task as the user named it (in the messages).
        task: the task with its default fields, or its class (where the defaults
            alone do not make a valid task).
        planner: a registered planner or ``MODULE:NAME``.
        items: :func:`parse_items` of the ``--set`` items.

    Returns:
        ``{name: value}`` for planner settings (``planner.`` dropped) and
        ``{"task.<field>": value}`` for task fields, as
        :func:`vimpc.experiments.planning.make` takes them.

    Raises:
        SettingError: the first bad item (in the order given).
    """
    p_rows = planner_rows(planner)
    t_rows = task_rows(task)
    out: dict[str, Any] = {}
    for key, (text, value) in items.items():
        if key.startswith("task."):
            out[key] = check_task_item(task_name, t_rows, key, text, value)
        else:
            name, checked = check_planner_item(planner, p_rows, key, text, value)
            out[name] = checked
    return out


__all__ = [
    "SettingError",
    "check_item",
    "check_planner_item",
    "check_run_settings",
    "check_task_item",
    "check_value",
    "item_error",
    "parse_items",
    "planner_rows",
    "split_item",
    "task_fields_of",
    "task_rows",
]
