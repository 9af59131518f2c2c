"""Planners by name (``PLANNERS``): every factory takes keyword arguments only.

``build_planner`` applies tuned settings (from :mod:`vimpc.tuning`) and then the
caller's overrides; a key that the factory does not accept is an error in both.
``register_planner`` adds a factory; ``MODULE:NAME`` (a module or ``.py`` file and a
factory in it) names one without registering it.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from typing import Any

from vimpc._loading import is_reference, load_attribute, one_line
from vimpc.planners.presets import (
    cem,
    cmaes,
    mppi,
    mppi_fixed_cov,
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
    "mppi_fixed_cov": mppi_fixed_cov,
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


def _check_factory(what: str, factory: Any) -> None:
    """Raise unless ``factory`` is a keyword factory taking horizon and action_dim."""
    if not callable(factory):
        raise ValueError(
            f"{what} needs a factory function, got {type(factory).__name__}"
        )
    params = inspect.signature(factory).parameters.values()
    if any(param.kind == param.VAR_KEYWORD for param in params):
        raise ValueError(
            f"{what}: the factory takes **kwargs; give it an explicit keyword "
            "signature, so that unknown settings are caught"
        )
    missing = {"horizon", "action_dim"} - accepted_kwargs(factory)
    if missing:
        raise ValueError(
            f"{what}: the factory must take the keywords horizon and "
            f"action_dim; missing: {', '.join(sorted(missing))}"
        )


def register_planner(
    name: str, factory: Callable[..., Planner], *, overwrite: bool = False
) -> None:
    """Add a planner factory to ``PLANNERS``, so that ``--planner name`` works.

    Args:
        name: the registry name (non-empty, without ``:``).
        factory: a keyword-only factory, ``factory(*, horizon, action_dim, ...) ->
            Planner``, like the built-in ones (STYLE.md section 3); ``vimpc run
            --set key=value`` passes its other keywords.
        overwrite: replace an existing entry instead of raising.

    Raises:
        ValueError: a bad name, a name already registered (without ``overwrite``),
            or a factory that is not callable, takes ``**kwargs`` or does not take
            ``horizon`` and ``action_dim`` as keywords.
    """
    if not isinstance(name, str) or not name or is_reference(name):
        raise ValueError(
            f"planner name must be a non-empty string without ':', got {name!r}"
        )
    if name in PLANNERS and not overwrite:
        raise ValueError(
            f"planner {name!r} is already registered; pass overwrite=True to replace it"
        )
    _check_factory(f"register_planner({name!r}, ...)", factory)
    PLANNERS[name] = factory


def load_planner(spec: str) -> Callable[..., Planner]:
    """The planner factory that a ``MODULE:NAME`` reference names.

    Args:
        spec: ``MODULE:NAME``; MODULE is an importable module or a ``.py`` path
            (relative to the working directory), NAME a keyword factory
            ``factory(*, horizon, action_dim, ...) -> Planner``.

    Returns:
        The factory (not registered; :func:`get_factory` resolves names and
        references alike).

    Raises:
        ValueError: a reference that does not import or does not name such a
            factory; the one-line message says which.
    """

    def is_factory(value: Any) -> bool:
        try:
            _check_factory("", value)
        except (TypeError, ValueError):
            return False
        return True

    _, factory = load_attribute(spec, "planner", is_factory)
    try:
        _check_factory(f"planner {spec!r}", factory)
    except TypeError as err:  # inspect.signature of a builtin
        raise ValueError(f"planner {spec!r}: {one_line(err)}") from err
    return factory


def get_factory(name: str) -> Callable[..., Planner]:
    """The factory of a registered planner or of a ``MODULE:NAME`` reference.

    Raises:
        KeyError: an unknown registry name (the message lists the valid ones).
        ValueError: a reference that does not resolve (see :func:`load_planner`).
    """
    if is_reference(name):
        return load_planner(name)
    if name not in PLANNERS:
        raise KeyError(
            f"unknown planner {name!r}; valid planners: {', '.join(sorted(PLANNERS))} "
            "(or MODULE:NAME)"
        )
    return PLANNERS[name]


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
        name: a key of ``PLANNERS`` or a ``MODULE:NAME`` reference to a factory.
        horizon: H, unless ``defaults`` or ``overrides`` set ``horizon``.
        action_dim: nu.
        defaults: tuned settings, usually ``vimpc.tuning.tuned_settings(task, name)``.
        overrides: the caller's settings, applied over ``defaults``.

    Returns:
        The planner.

    Raises:
        KeyError: unknown planner name (the message lists the valid ones).
        ValueError: a reference that does not resolve, or a key of ``defaults`` or ``overrides`` that the factory does not
            accept (the message names it and lists the valid settings).
    """
    factory = get_factory(name)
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
    "get_factory",
    "load_planner",
    "register_planner",
    "sampling_planner",
    "vimpc",
]
