"""Planners by name (``PLANNERS``): every factory takes keyword arguments only.

``build_planner`` applies a task's defaults (only those a factory accepts) and then
the caller's overrides (which must all be accepted); ``register_planner`` adds a
factory.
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


def register_planner(
    name: str, factory: Callable[..., Planner], *, overwrite: bool = False
) -> None:
    """Add a planner factory to ``PLANNERS``, so that ``--planner name`` works.

    Args:
        name: the registry name (non-empty).
        factory: a keyword-only factory, ``factory(*, horizon, action_dim, ...) ->
            Planner``, like the built-in ones (STYLE.md section 3); ``vimpc run
            --set key=value`` passes its other keywords.
        overwrite: replace an existing entry instead of raising.

    Raises:
        ValueError: a bad name, a name already registered (without ``overwrite``),
            or a factory that is not callable or does not take ``horizon`` and
            ``action_dim`` as keywords.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"planner name must be a non-empty string, got {name!r}")
    if name in PLANNERS and not overwrite:
        raise ValueError(
            f"planner {name!r} is already registered; pass overwrite=True to replace it"
        )
    if not callable(factory):
        raise ValueError(
            f"register_planner({name!r}, ...) needs a factory function, got "
            f"{type(factory).__name__}"
        )
    missing = {"horizon", "action_dim"} - accepted_kwargs(factory)
    if missing:
        raise ValueError(
            f"planner factory {name!r} must accept the keywords horizon and "
            f"action_dim; missing: {', '.join(sorted(missing))}"
        )
    PLANNERS[name] = factory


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


__all__ = [
    "PLANNERS",
    "SamplingState",
    "build_planner",
    "register_planner",
    "sampling_planner",
    "vimpc",
]
