"""Planners by name (``PLANNERS``): every factory takes keyword arguments only.

``build_planner`` applies a task's defaults (only those a factory accepts) and then
the caller's overrides (which must all be accepted).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from typing import Any

from vimpc.planners.presets import (
    cem,
    cmaes,
    mppi,
    paets,
    pets,
    prop_cem,
    random_shooting,
    vimpc,
)
from vimpc.planners.sampling import SamplingState, sampling_planner
from vimpc.planners.smc import smc_sir, smc_sis
from vimpc.planners.svmpc import svmpc, svmpc_plc
from vimpc.planners.svtrajopt import svtrajopt
from vimpc.types import Planner

PLANNERS: dict[str, Callable[..., Planner]] = {
    "cem": cem,
    "mppi": mppi,
    "prop_cem": prop_cem,
    "cmaes": cmaes,
    "pets": pets,
    "paets": paets,
    "random_shooting": random_shooting,
    "smc_sir": smc_sir,
    "smc_sis": smc_sis,
    "svmpc": svmpc,
    "svmpc_plc": svmpc_plc,
    "svtrajopt": svtrajopt,
}


def accepted_kwargs(factory: Callable[..., Any]) -> set[str]:
    """Keyword names a factory accepts (factories have explicit signatures)."""
    return set(inspect.signature(factory).parameters)


def build_planner(
    name: str,
    *,
    horizon: int,
    action_dim: int,
    defaults: Mapping[str, Any] | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> Planner:
    """The planner called ``name`` with task defaults and user overrides.

    Args:
        name: a key of ``PLANNERS``.
        horizon: H.
        action_dim: nu.
        defaults: task defaults; keys the factory does not accept are dropped.
        overrides: user settings; an unknown key raises.

    Returns:
        The planner.

    Raises:
        KeyError: unknown planner name (the message lists the valid ones).
        ValueError: an override the factory does not accept.
    """
    if name not in PLANNERS:
        raise KeyError(
            f"unknown planner {name!r}; valid planners: {', '.join(sorted(PLANNERS))}"
        )
    factory = PLANNERS[name]
    accepted = accepted_kwargs(factory)
    kwargs = {k: v for k, v in (defaults or {}).items() if k in accepted}
    for key, value in (overrides or {}).items():
        if key not in accepted:
            raise ValueError(
                f"planner {name!r} has no setting {key!r}; valid: {', '.join(sorted(accepted - {'horizon', 'action_dim'}))}"
            )
        kwargs[key] = value
    kwargs.setdefault("horizon", horizon)
    kwargs.setdefault("action_dim", action_dim)
    return factory(**kwargs)


__all__ = ["PLANNERS", "SamplingState", "build_planner", "sampling_planner", "vimpc"]
