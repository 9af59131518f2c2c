"""Result files and settings text: atomic writes, strict JSON, ``key=value`` parsing.

Every file that vimpc writes (JSON results, checkpoints, metrics, figures) goes
through :func:`atomic_path`: the content is written to a temporary file in the
destination's directory, flushed and fsynced, then moved into place with
``os.replace``, so a run killed at any moment leaves the old file or the new one,
never half of one, and no temporary file behind.

JSON is strict (RFC 8259): :func:`json_safe` turns NumPy and JAX values into plain
Python ones and every non-finite float (NaN, ``inf``) into ``None``, so the output
never holds the ``NaN``/``Infinity`` tokens that strict parsers reject, and
``json.dumps(..., allow_nan=False)`` never raises on it.

``--set KEY=VALUE`` (``vimpc run``, ``plan``) and the ``key=value`` settings of
``vimpc train`` are read by :func:`parse_assignment`.
"""

from __future__ import annotations

import ast
import contextlib
import json
import math
import os
import stat
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np


def current_umask() -> int:
    """The process's file-mode creation mask (read without changing it on Linux)."""
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    # Elsewhere the mask can only be read by setting it (and setting it back).
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _final_mode(path: Path) -> int:
    try:
        return stat.S_IMODE(path.stat().st_mode)
    except OSError:
        return 0o666 & ~current_umask()


def ensure_dir(path: str | os.PathLike, *, what: str = "--out") -> list[Path]:
    """Create the folder ``path`` (and its parents) and check that files can be written there.

    Checked before any work, so that a command with an unusable ``--out`` fails at
    once instead of after computing its results.

    Args:
        path: the folder.
        what: the option's name, for the message.

    Returns:
        The folders this call created, parents first (for a caller that removes them
        again if the command fails).

    Raises:
        ValueError: a part of the path is a file, or the folder cannot be created or
            written to (the message names the path and the reason).
    """
    if not os.fspath(path).strip():
        raise ValueError(f"{what} is empty; give a folder")
    path = Path(path)
    if "\0" in str(path):
        raise ValueError(f"{what} {str(path)!r} is not a valid path (a NUL character)")
    missing = []
    probe = path
    while not probe.exists() and not probe.is_symlink():
        missing.append(probe)
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        kind = "the file" if probe == path else "under the file"
        raise ValueError(
            f"{what} {str(path)!r} must be a folder; it is {kind} {str(probe)!r}"
        )
    created: list[Path] = []
    try:
        for folder in reversed(missing):
            folder.mkdir()
            created.append(folder)
        fd, name = tempfile.mkstemp(dir=path, prefix=".vimpc-write-test.")
        os.close(fd)
        os.unlink(name)
    except OSError as err:
        remove_empty_dirs(created)
        reason = err.strerror or type(err).__name__
        raise ValueError(
            f"{what} {str(path)!r}: cannot write there ({reason})"
        ) from None
    return created


def remove_empty_dirs(folders: Iterable[Path]) -> None:
    """Remove the given folders, deepest first, where they are (still) empty."""
    for folder in sorted(folders, key=lambda p: len(p.parts), reverse=True):
        with contextlib.suppress(OSError):
            folder.rmdir()


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path beside ``path`` that replaces it when the block succeeds.

    The caller writes the whole file to the yielded path (by name, e.g. a figure's
    ``savefig``); on leaving the block the file is fsynced and renamed onto
    ``path``. If the block raises, the temporary file is removed and ``path`` is
    left as it was.

    Args:
        path: the destination; its directory is created if needed.

    Yields:
        The temporary path, in the same directory and with the same suffix.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(
        dir=path.parent, prefix=f".{path.name}.", suffix=f"{path.suffix}.tmp"
    )
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with open(tmp, "rb") as handle:
            os.fsync(handle.fileno())
        # mkstemp creates the file 0600; the result gets the mode that open() would
        # give it: an existing file's own, else 0666 less the umask.
        os.chmod(tmp, _final_mode(path))
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, ``os.replace``).

    Args:
        path: the destination.
        data: the whole content.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def write_npz(path: str | os.PathLike, arrays: Mapping[str, Any]) -> Path:
    """Write arrays to ``path`` as one uncompressed ``.npz`` atomically.

    Args:
        path: the destination (its name is kept as given, no suffix is added).
        arrays: ``{name: array}``.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    with atomic_path(path) as tmp, open(tmp, "wb") as handle:
        np.savez(handle, **{name: np.asarray(a) for name, a in arrays.items()})
    return Path(path)


def json_safe(value: Any) -> Any:
    """``value`` as plain JSON types, with every non-finite float as ``None``.

    Mappings become dicts with string keys, tuples, lists and arrays become lists,
    NumPy and JAX scalars become Python numbers, paths become strings.

    Args:
        value: a nest of the above.

    Returns:
        The converted value (a new object; ``value`` is not changed).

    Raises:
        TypeError: a value of another type (named in the message).
    """
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if isinstance(value, np.generic):
        return json_safe(value.item())
    if hasattr(value, "__array__") and hasattr(value, "dtype"):
        # NumPy and JAX arrays.
        return json_safe(np.asarray(value).tolist())
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def dumps(value: Any, *, indent: int | None = None) -> str:
    """Strict JSON text of ``value`` (through :func:`json_safe`: NaN becomes null)."""
    return json.dumps(json_safe(value), indent=indent, allow_nan=False)


def write_json(path: str | os.PathLike, payload: Any, *, indent: int = 2) -> Path:
    """Write ``payload`` as strict JSON (and a final newline) to ``path`` atomically.

    Args:
        path: the destination.
        payload: anything :func:`json_safe` accepts.
        indent: JSON indentation.

    Returns:
        ``path`` as a :class:`~pathlib.Path`.
    """
    return atomic_write_text(path, dumps(payload, indent=indent) + "\n")


def write_json_lines(path: str | os.PathLike, rows: Iterable[Any]) -> Path:
    """Write one strict JSON object per line to ``path`` atomically."""
    return atomic_write_text(path, "".join(dumps(row) + "\n" for row in rows))


def as_tuples(value: Any) -> Any:
    """``value`` with every list and tuple, at any depth, as a tuple (hashable)."""
    if isinstance(value, list | tuple):
        return tuple(as_tuples(v) for v in value)
    return value


def parse_value(text: str) -> Any:
    """Read one setting's value from text.

    ``true``/``false`` (any case) are booleans, ``none``/``null`` are None, a Python
    literal is its value with every list read as a tuple (settings are hashable:
    ``64,64`` and ``[64, 64]`` are ``(64, 64)``), and anything else is the text
    itself. Surrounding spaces are ignored.

    Args:
        text: the text after ``=``.

    Returns:
        The value.
    """
    text = text.strip()
    lowered = text.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    if lowered in ("none", "null"):
        return None
    try:
        value = ast.literal_eval(text)
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        return text
    return as_tuples(value)


def parse_assignment(item: str) -> tuple[str, Any]:
    """Split ``key=value`` at the first ``=`` and read the value (:func:`parse_value`).

    Args:
        item: the raw text, e.g. ``"num_samples=100"``.

    Returns:
        ``(key, value)``, the key without surrounding spaces.

    Raises:
        ValueError: no ``=`` or an empty key (the message names ``item``).
    """
    key, sep, text = item.partition("=")
    if not sep or not key.strip():
        raise ValueError(f"expected key=value, got {item!r}")
    return key.strip(), parse_value(text)


def parse_assignments(items: Iterable[str] | None) -> dict[str, Any]:
    """``{key: value}`` of ``key=value`` strings (a repeated key: the last value)."""
    return dict(parse_assignment(item) for item in items or ())


__all__ = [
    "as_tuples",
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_text",
    "current_umask",
    "dumps",
    "ensure_dir",
    "json_safe",
    "parse_assignment",
    "parse_assignments",
    "parse_value",
    "remove_empty_dirs",
    "write_json",
    "write_json_lines",
    "write_npz",
]
