"""The distribution interface of the sampling (VI-MPC) planners.

A :class:`Distribution` is a NamedTuple of pure functions over an immutable parameter
state, in the manner of optax's ``GradientTransformation``. Sampling is split into
drawing standard-normal base noise (done once by the planner from ``key_sample``, so
that two planners given the same key see the same noise) and transforming it here.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

from vimpc.particles import check_fill
from vimpc.types import Array, Key


class Distribution(NamedTuple):
    """A variational family over control sequences ``[H, nu]``.

    Attributes:
        init: ``(key, nominal[H, nu] | None) -> params``.
        sample: ``(key, params, noise[N, H, nu]) -> controls[N, H, nu]`` from base
            noise; ``key`` is for discrete choices (mixture components) only.
        log_prob: ``(params, controls[N, H, nu]) -> [N]`` log-density.
        update: ``(params, controls[N, H, nu], log_weights[N]) -> params``, the
            weighted moment matching or EM step.
        mean: ``(key, params) -> controls[H, nu]``, the sequence to execute.
        shift: ``(params, num_steps) -> params``.
        component_weights: ``(params) -> [K]``.
        component_means: ``(params) -> [K, H, nu]``.
        horizon: H.
        action_dim: nu.
        num_components: K (1 for a Gaussian).
    """

    init: Callable[[Key, Array | None], Any]
    sample: Callable[[Key, Any, Array], Array]
    log_prob: Callable[[Any, Array], Array]
    update: Callable[[Any, Array, Array], Any]
    mean: Callable[[Key, Any], Array]
    shift: Callable[[Any, int], Any]
    component_weights: Callable[[Any], Array]
    component_means: Callable[[Any], Array]
    horizon: int
    action_dim: int
    num_components: int


def check_common(
    horizon: int,
    action_dim: int,
    init_std: float,
    std_min: float,
    smoothing: float,
    fill: str,
) -> None:
    """Validate the arguments shared by the distribution factories."""
    if horizon < 1:
        raise ValueError(f"horizon must be >= 1, got {horizon}")
    if action_dim < 1:
        raise ValueError(f"action_dim must be >= 1, got {action_dim}")
    if not init_std > 0:
        raise ValueError(f"init_std must be > 0, got {init_std}")
    if not 0 <= std_min <= init_std:
        raise ValueError(f"std_min must be in [0, init_std={init_std}], got {std_min}")
    if not 0 <= smoothing <= 1:
        raise ValueError(f"smoothing must be in [0, 1], got {smoothing}")
    check_fill(fill)
