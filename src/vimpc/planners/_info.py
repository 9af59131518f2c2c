"""The one place where planners fill their fixed-shape :class:`PlanInfo`."""

from __future__ import annotations

import jax.numpy as jnp

from vimpc import optimality as opt
from vimpc.types import Array, PlanInfo


def plan_info(
    costs: Array,
    log_weights: Array,
    *,
    component_weights: Array,
    ess_per_depth: Array,
    ess: Array | None = None,
    num_finite: Array | None = None,
) -> PlanInfo:
    """Diagnostics of one iteration from its sample costs and log-weights.

    Args:
        costs: ``[N]`` sanitised per-sample costs (``+inf`` where not finite).
        log_weights: ``[N]`` normalised log-weights.
        component_weights: ``[K]`` mixture or particle weights.
        ess_per_depth: ``[D]`` ESS per iteration or depth.
        ess: the ESS to report (default: that of ``log_weights``).
        num_finite: samples with a finite cost (default: counted from ``costs``).

    Returns:
        The info; ``mean_cost`` averages the finite costs only.
    """
    finite = jnp.isfinite(costs)
    if num_finite is None:
        num_finite = finite.sum().astype(jnp.int32)
    count = jnp.maximum(finite.sum(), 1).astype(costs.dtype)
    return PlanInfo(
        costs=costs,
        log_weights=log_weights,
        ess=opt.effective_sample_size(log_weights) if ess is None else ess,
        best_cost=jnp.min(costs),
        mean_cost=jnp.sum(jnp.where(finite, costs, 0.0)) / count,
        num_finite=num_finite,
        component_weights=component_weights,
        ess_per_depth=ess_per_depth,
    )
