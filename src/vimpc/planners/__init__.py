"""Planners by name (``PLANNERS``): every factory takes keyword arguments only.

``build_planner`` applies tuned settings (from :mod:`vimpc.tuning`) and then the
caller's overrides; a key that the factory does not accept is an error in both.
``register_planner`` adds a factory.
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
    return {
        param.name
        for param in inspect.signature(factory).parameters.values()
        if param.kind in (param.KEYWORD_ONLY, param.POSITIONAL_OR_KEYWORD)
    }


def _setting_error(name: str, key: str, accepted: set[str], where: str) -> ValueError:
    valid = ", ".join(sorted(accepted - {"action_dim"}))
    return ValueError(f"planner {name!r} has no setting {key!r}{where}; valid: {valid}")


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
            or a factory that is not callable, takes ``**kwargs`` or does not take
            ``horizon`` and ``action_dim`` as keywords.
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
    if any(
        param.kind == param.VAR_KEYWORD
        for param in inspect.signature(factory).parameters.values()
    ):
        raise ValueError(
            f"planner factory {name!r} takes **kwargs; list its settings as "
            "keyword arguments"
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
    """The planner called ``name`` with tuned settings and user overrides.

    Args:
        name: a key of ``PLANNERS``.
        horizon: H, unless ``defaults`` or ``overrides`` set ``horizon``.
        action_dim: nu.
        defaults: tuned settings, usually ``vimpc.tuning.tuned_settings(task, name)``.
        overrides: the caller's settings, applied over ``defaults``.

    Returns:
        The planner.

    Raises:
        KeyError: unknown planner name (the message lists the valid ones).
        ValueError: a key of ``defaults`` or ``overrides`` that the factory does not
            accept (the message names it and lists the valid settings).
    """
    if name not in PLANNERS:
        raise KeyError(
            f"unknown planner {name!r}; valid planners: {', '.join(sorted(PLANNERS))}"
        )
    factory = PLANNERS[name]
    accepted = accepted_kwargs(factory)
    kwargs: dict[str, Any] = {}
    for where, settings in ((" (in defaults)", defaults), ("", overrides)):
        for key, value in (settings or {}).items():
            if key not in accepted:
                raise _setting_error(name, key, accepted, where)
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
