"""Shared types and protocols of vimpc: planners, problems, models and plan infos.

Everything here is structure, no algorithm. The contracts are those of DESIGN.md
section 3:

* a **problem** evaluates a batch of control sequences, ``evaluate(key,
  controls[N, H, nu]) -> costs[N, P]`` (P trajectory samples per sequence), and steps a
  batch of states, ``step(key, step_state, states[N, nx], actions[N, nu]) ->
  (next_states, costs[N])``, after ``init_step(key, num_rows)`` has drawn what stays
  fixed for each row over the steps;
* a **model** advances a batch of rows, ``step(key, rollout_state, states[R, nx],
  actions[R, nu]) -> next_states[R, nx]``, after ``init_rollout(key, num_rows)`` (a
  whole-batch rollout) or ``init_step(key, num_rows)`` (sequential steps whose rows may
  be resampled) has drawn whatever must stay fixed along one rollout (the member of a
  TS-infinity ensemble); a model may also offer ``simulate(keys[H], rollout_state,
  states[R, nx], actions[R, H, nu]) -> next_states[R, H, nx]``, every step of a
  rollout in one call (a host simulator's one host call), which the planners'
  rollout then uses (:mod:`vimpc.models.horizon`);
* a **planner** is a NamedTuple of pure functions built by a keyword-only factory.

Controls are always in normalised units, ``[-1, 1]`` per axis; tasks scale them to the
actuators.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple, Protocol, runtime_checkable

import jax

Array = jax.Array
Key = jax.Array
PyTree = Any

CONTROL_LOW = -1.0
CONTROL_HIGH = 1.0


@runtime_checkable
class Problem(Protocol):
    """What sequence and sequential planners consume.

    Attributes:
        state: the current state ``[nx]`` from which sequences are evaluated.
        horizon: not part of the protocol; planners take ``H`` from the controls.
    """

    state: Array

    def evaluate(self, key: Key, controls: Array) -> Array:
        """Costs ``[N, P]`` of the control sequences ``[N, H, nu]`` from ``state``."""
        ...

    def init_step(self, key: Key, num_rows: int) -> PyTree:
        """What stays fixed for each of ``num_rows`` rows over sequential steps.

        ``None`` if nothing does. Every leaf has the rows on its leading axis, so a
        planner that resamples rows takes each row's entry along with its state
        (:func:`vimpc.particles.take_rows`): a TS-infinity row keeps its member.
        """
        ...

    def step(
        self, key: Key, step_state: PyTree, states: Array, actions: Array
    ) -> tuple[Array, Array]:
        """One transition of a batch: ``(next_states[N, nx], costs[N])``.

        ``step_state`` comes from :meth:`init_step`, its rows resampled along with
        ``states`` where the planner resampled them.
        """
        ...


@runtime_checkable
class Model(Protocol):
    """A batched dynamics model (analytic, learned ensemble or simulator)."""

    def init_rollout(self, key: Key, num_rows: int) -> PyTree:
        """Per-rollout randomness that stays fixed over time (``None`` if there is none)."""
        ...

    def init_step(self, key: Key, num_rows: int) -> PyTree:
        """The same randomness per row (leading axis R), for rows that may be resampled."""
        ...

    def step(
        self, key: Key, rollout_state: PyTree, states: Array, actions: Array
    ) -> Array:
        """Next states ``[R, nx]`` of the rows ``states[R, nx]``, ``actions[R, nu]``.

        ``rollout_state`` is that of :meth:`init_rollout` or :meth:`init_step`.
        """
        ...

    # Optional, not part of the protocol's required methods:
    # ``simulate(keys[H], rollout_state, states[R, nx], actions[R, H, nu]) ->
    # next_states[R, H, nx]``, the same transitions as H calls of ``step`` with
    # ``keys[t]`` at step t, in one call (see vimpc.models.horizon).


class PlanInfo(NamedTuple):
    """Fixed-shape diagnostics of one ``plan`` call (the last optimisation iteration).

    Attributes:
        costs: ``[N]`` float, per-sample cost (mean over the P trajectories).
        log_weights: ``[N]`` float, normalised log-weights of the samples.
        ess: ``[]`` float, effective sample size ``1 / sum(w^2)``.
        best_cost: ``[]`` float, lowest finite cost of the last iteration.
        mean_cost: ``[]`` float, mean finite cost of the last iteration.
        num_finite: ``[]`` int32, samples of the last iteration with a finite cost; 0
            means that the update was skipped and the distribution kept unchanged.
        component_weights: ``[K]`` float, mixture weights or particle weights
            (``[1]`` for a single Gaussian).
        ess_per_depth: ``[D]`` float, ESS after each depth (SMC) or iteration.
    """

    costs: Array
    log_weights: Array
    ess: Array
    best_cost: Array
    mean_cost: Array
    num_finite: Array
    component_weights: Array
    ess_per_depth: Array


class Planner(NamedTuple):
    """A planner: pure functions over an immutable state that holds no key.

    Attributes:
        init: ``(key, nominal[H, nu] | None) -> state``.
        plan: ``(key, state, problem) -> (controls[H, nu], state, PlanInfo)``; runs
            every optimisation iteration in one ``lax.scan`` and never shifts.
        shift: ``(state, num_steps) -> state``; rolls the plan forward in time.
        posterior: ``(key, state, num) -> (controls[num, H, nu], log_weights[num])``,
            draws from the planner's current posterior over control sequences (used
            to draw figures and count modes).
        horizon: the planning horizon H.
        action_dim: nu.
        components: ``(state) -> (means[K, H, nu], weights[K])`` or None: the
            posterior's components and their weights (summing to 1), from which
            route modes and their mass are counted: a mixture's component means
            and weights pi, a Gaussian's mean (K = 1), or the weighted particles
            of a particle planner. None for a planner without such a summary;
            callers then count modes on draws from ``posterior``.
    """

    init: Callable[..., PyTree]
    plan: Callable[[Key, PyTree, Any], tuple[Array, PyTree, PlanInfo]]
    shift: Callable[[PyTree, int], PyTree]
    posterior: Callable[[Key, PyTree, int], tuple[Array, Array]]
    horizon: int
    action_dim: int
    components: Callable[[PyTree], tuple[Array, Array]] | None = None
