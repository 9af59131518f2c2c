"""vimpc: model predictive control as probabilistic inference, in JAX.

VI-MPC and PaETS (Okada & Taniguchi 2019, https://arxiv.org/abs/1907.04202), Stein
variational MPC (Lambert et al. 2020, https://arxiv.org/abs/2011.07641) and SMC
planning (Piché et al. 2018, https://arxiv.org/abs/1811.00353) behind one planner
interface. The subpackages (``vimpc.planners``, ``vimpc.tasks``, ``vimpc.rl``, ...)
are imported on demand: ``import vimpc`` alone imports neither JAX nor NumPy, and
``vimpc.load`` imports the MBRL loop on first use.
"""

from __future__ import annotations

import importlib.metadata
from typing import Any

from vimpc import _xla_flags

# Before any JAX backend starts: XLA CPU's YNNPACK reductions are slow for sampling
# MPC (vimpc/_xla_flags.py, docs/speed.md).
_xla_flags.apply()

try:
    __version__ = importlib.metadata.version("vimpc")
except importlib.metadata.PackageNotFoundError:  # a source tree, not installed
    __version__ = "unknown"

#: Public names imported on first access: name -> module.
_LAZY = {
    "load": "vimpc.rl.saved_run",
    "LoadedRun": "vimpc.rl.saved_run",
    "LoadedSAC": "vimpc.rl.saved_run",
}


def __getattr__(name: str) -> Any:
    """``vimpc.load``, ``vimpc.LoadedRun`` and ``LoadedSAC``, imported on first access (PEP 562)."""
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'vimpc' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY])


__all__ = ["LoadedRun", "LoadedSAC", "__version__", "load"]
