"""Registry of paper reproductions run by ``vimpc reproduce NAME``.

Each reproduction is one module of :mod:`vimpc.experiments`, named after it
(``svmpc_table6``, ``svtrajopt_fig5``, ``smcp_toy``, ``pets_cartpole``,
``paets_locomotion``); helpers shared by the reproductions of one paper live in
``_lambert.py`` (Lambert et al. 2020) and ``_mbrl.py`` (the MBRL runs). Each entry
maps a name to a function ``run(*, quick: bool, out_dir: pathlib.Path,
seed: int) -> dict`` that returns ``{"rows": [...], "figures": [...]}``: rows are
``{"label": ..., <metrics>..., "paper": {<metrics>...}}`` with the paper's row names
(lower-case, hyphens) and the metric names of ``vimpc run``; figures are paths under
``out_dir``. Entries are imported lazily so that optional dependencies load only for
the reproduction that needs them.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

# name -> "module:function"
REPRODUCTIONS: dict[str, str] = {
    "pets-cartpole": "vimpc.experiments.pets_cartpole:pets_cartpole",
    "paets-locomotion": "vimpc.experiments.paets_locomotion:paets_locomotion",
    "paets-table2": "vimpc.experiments.paets_table2:run_table2",
    "svmpc-table6": "vimpc.experiments.svmpc_table6:run_table6",
    "svmpc-arm": "vimpc.experiments.svmpc_arm:run_arm",
    "svmpc-halfcheetah": "vimpc.experiments.svmpc_halfcheetah:run_halfcheetah",
    "svtrajopt-fig5": "vimpc.experiments.svtrajopt_fig5:run_fig5",
    "smcp-toy": "vimpc.experiments.smcp_toy:run",
    "smcp-mujoco": "vimpc.experiments.smcp_mujoco:run",
    "smcp-planar": "vimpc.experiments.smcp_planar:run",
    "smcp-planar-value": "vimpc.experiments.smcp_planar_value:run",
}


def get(name: str) -> Callable[..., dict[str, Any]]:
    """The run function of reproduction ``name``."""
    if name not in REPRODUCTIONS:
        valid = ", ".join(sorted(REPRODUCTIONS)) or "(none)"
        raise KeyError(f"unknown reproduction {name!r}; valid: {valid}")
    module, func = REPRODUCTIONS[name].split(":")
    return getattr(importlib.import_module(module), func)
