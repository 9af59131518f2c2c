"""The XLA flag vimpc adds for the CPU before JAX starts its backend (docs/speed.md).

Recent XLA CPU builds hand reductions to YNNPACK (``__ynn_fusion``). For the shapes of
sampling-based MPC those are many times slower than XLA's own loops: the sum over the
4096 samples of an MPPI update took 9.3 ms instead of 0.57 ms, and the per-row cost
sums of a rollout step were slower too (docs/speed.md; the same regression and
workaround are reported upstream as jax-ml/jax#37465). YNNPACK's matrix products
were slower too for the ensemble's batched ``[E, B, 200] x [E, 200, 200]`` products
(PETS steps 1.1-1.5x slower in alternating runs, docs/speed.md). ``import vimpc``
therefore adds
``--xla_cpu_experimental_ynn_fusion_type=-reduce,-dot,-individual_dot`` to
``XLA_FLAGS`` (``-reduce`` alone where the jaxlib does not name the two dot fusion
types) when

* the variable does not already set that flag (a user's own setting wins),
* ``VIMPC_XLA_FLAGS`` is not ``0``/``off``/``false``/``no`` (the opt-out), and
* the installed jaxlib knows the flag (an unknown flag would stop XLA at start-up;
  the flag's name is looked up in jaxlib's shared libraries, without importing them).

XLA reads ``XLA_FLAGS`` once, when JAX creates its first backend, so the flag only
takes effect when ``vimpc`` is imported before the first JAX computation of the
process. It changes how sums are computed, not what is computed (the order of
floating-point additions may differ in the last bits).
"""

from __future__ import annotations

import functools
import importlib.util
import mmap
import os
from collections.abc import MutableMapping
from pathlib import Path

FLAG_NAME = "xla_cpu_experimental_ynn_fusion_type"
#: The fusion types removed from YNNPACK's list, and the names by which the
#: jaxlib's library shows that it knows them (an unknown type stops XLA at start-up).
_TYPES = (
    ("-reduce", None),
    ("-dot", "LIBRARY_FUSION_TYPE_DOT"),
    ("-individual_dot", "LIBRARY_FUSION_TYPE_INDIVIDUAL_DOT"),
)
ENV_VAR = "VIMPC_XLA_FLAGS"
_OFF = ("0", "off", "false", "no")


def jaxlib_strings(needles: tuple[str, ...]) -> frozenset[str]:
    """Which of ``needles`` a shared library of the installed jaxlib contains."""
    spec = importlib.util.find_spec("jaxlib")
    if spec is None or not spec.submodule_search_locations:
        return frozenset()
    found: set[str] = set()
    for folder in spec.submodule_search_locations:
        for lib in sorted(Path(folder).glob("*.so*")):
            try:
                if lib.stat().st_size < 2**20:
                    continue  # the flags live in the large XLA library
                with (
                    open(lib, "rb") as fh,
                    mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as data,
                ):
                    found.update(n for n in needles if data.find(n.encode()) >= 0)
            except (OSError, ValueError):
                continue
    return frozenset(found)


def jaxlib_knows(flag_name: str) -> bool:
    """Whether a shared library of the installed jaxlib contains ``flag_name``."""
    return flag_name in jaxlib_strings((flag_name,))


def flag_for(found: frozenset[str]) -> str:
    """The flag for a jaxlib whose library contains the strings ``found``."""
    types = [t for t, name in _TYPES if name is None or name in found]
    return f"--{FLAG_NAME}={','.join(types)}"


@functools.cache
def flag() -> str | None:
    """The flag :func:`apply` adds for the installed jaxlib (None: it knows none)."""
    found = jaxlib_strings((FLAG_NAME, *(n for _, n in _TYPES if n)))
    return flag_for(found) if FLAG_NAME in found else None


def apply(environ: MutableMapping[str, str] | None = None) -> bool:
    """Add :func:`flag` to ``XLA_FLAGS`` where the module docstring says so.

    Args:
        environ: the environment to change (default ``os.environ``).

    Returns:
        Whether the flag was added.
    """
    environ = os.environ if environ is None else environ
    if environ.get(ENV_VAR, "").strip().lower() in _OFF:
        return False
    flags = environ.get("XLA_FLAGS", "")
    if FLAG_NAME in flags or flag() is None:
        return False
    environ["XLA_FLAGS"] = f"{flags} {flag()}".strip()
    return True
