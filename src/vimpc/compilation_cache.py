"""The persistent compilation cache of the ``vimpc`` command (docs/speed.md).

XLA programs that ``vimpc`` compiles are stored on disk by JAX's persistent
compilation cache, so that a second invocation with the same settings compiles
nothing and starts at once. The folder is ``$VIMPC_COMPILATION_CACHE`` where that is
set to a path, ``0``/``off``/``false``/``no`` turns the cache off, and by default it is
``vimpc/jax`` under the user's cache folder (``$XDG_CACHE_HOME``, else
``~/.cache``). A cache folder set through JAX itself (``JAX_COMPILATION_CACHE_DIR`` or
``jax.config``) is left as it is.

Library users call :func:`enable` themselves (before the first ``jit`` call); the
library's core never does.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV_VAR = "VIMPC_COMPILATION_CACHE"
_OFF = ("0", "off", "false", "no", "none")


def default_dir() -> Path:
    """``vimpc/jax`` under ``$XDG_CACHE_HOME`` (or ``~/.cache``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(
        os.path.expanduser("~"), ".cache"
    )
    return Path(base) / "vimpc" / "jax"


def cache_dir() -> Path | None:
    """The folder :func:`enable` would use, or None where the cache is off."""
    value = os.environ.get(ENV_VAR)
    if value is None or not value.strip():
        return default_dir()
    if value.strip().lower() in _OFF:
        return None
    return Path(value).expanduser()


def enable(path: str | os.PathLike | None = None) -> Path | None:
    """Turn on JAX's persistent compilation cache for every program, however quick.

    Args:
        path: the cache folder; None: :func:`cache_dir` (which may say off).

    Returns:
        The folder in use, or None where the cache stays off.
    """
    import jax

    current = jax.config.jax_compilation_cache_dir
    if current:  # set through JAX itself: respected
        folder = Path(current)
    else:
        folder = Path(path) if path is not None else cache_dir()
        if folder is None:
            return None
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError:
            return None  # an unwritable cache folder must not stop a run
        jax.config.update("jax_compilation_cache_dir", str(folder))
    # Cache every program: the MPC steps compile in well under JAX's 1 s default.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    return folder
