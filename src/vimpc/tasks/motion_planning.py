"""Planar motion planning on a smooth obstacle map (SV-TrajOpt, fig. 5, app. K).

Lambert et al., *Stein Variational Model Predictive Control*, CoRL 2020,
https://arxiv.org/abs/2011.07641, sec. 6 ("Motion Planning") and app. K.

A velocity-controlled single integrator ``x' = x + dt u`` on the plane (deterministic),
``u`` = normalised action times ``max_speed``. The obstacle map is a bimodal mixture of
Gaussians; ``p_obs(x) = sum_k w_k exp(-||x - mu_k||^2 / (2 s_k^2))`` (peak about 0.5)
stands for the probability of collision, and the costs are eq. (97)-(98):
``c(x) = 1e5 p_obs(x)``, ``c_T(x) = 1000 ||x - g||^2``.

The paper gives no coordinates; here the start (-4, 0) and the goal (4, 0) face two
overlapping components at (0, +-0.6) (std 0.5), so that the straight line is blocked and
there are two routes, above and below. For drawing and route counting each component
is a circle of radius 2 s_k, and "collision" means entering one of those circles.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from vimpc.tasks.base import Planar
from vimpc.types import Array, Key


@dataclasses.dataclass(frozen=True)
class MotionPlanning2D(Planar):
    """Single integrator among a Gaussian-mixture cost map (fig. 5).

    Attributes:
        dt: integration step.
        max_speed: speed of a unit normalised action.
        obstacle_weight: 1e5 of eq. (97).
        goal_weight: 1000 of eq. (98).
        mixture: ``((mx, my, std, weight), ...)`` the obstacle components.
        goal_radius: success radius around the goal.
    """

    name = "motion_planning_2d"
    state_dim = 2
    action_dim = 2
    episode_length: int = 64
    horizon: int = 64
    start: tuple[float, float] = (-4.0, 0.0)
    goal: tuple[float, float] = (4.0, 0.0)
    mixture: tuple[tuple[float, float, float, float], ...] = (
        (0.0, 0.6, 0.5, 0.5),
        (0.0, -0.6, 0.5, 0.5),
    )
    obstacles: tuple[tuple[float, float, float], ...] = (
        (0.0, 0.6, 1.0),
        (0.0, -0.6, 1.0),
    )
    bounds: tuple[float, float] = (-5.0, 5.0)
    dt: float = 0.1
    max_speed: float = 3.0
    obstacle_weight: float = 1e5
    goal_weight: float = 1000.0
    goal_radius: float = 0.3

    def initial_state(self, key: Key) -> Array:
        """At ``start``."""
        del key
        return jnp.asarray(self.start, jnp.float32)

    def p_obs(self, position: Array) -> Array:
        """The smooth collision probability ``p_obs(x)`` of ``position[..., 2]``."""
        comps = jnp.asarray(self.mixture, position.dtype)
        comps = comps.reshape((1,) * (position.ndim - 1) + comps.shape)
        diff = position[..., None, :] - comps[..., :2]
        sq = jnp.sum(diff**2, axis=-1)
        return jnp.sum(comps[..., 3] * jnp.exp(-0.5 * sq / comps[..., 2] ** 2), axis=-1)

    def in_collision(self, position: Array) -> Array:
        """Inside one of the obstacle circles (bool ``[...]``)."""
        obstacles = jnp.asarray(self.obstacles, position.dtype)
        obstacles = obstacles.reshape((1,) * (position.ndim - 1) + obstacles.shape)
        diff = position[..., None, :] - obstacles[..., :2]
        return jnp.any(jnp.sum(diff**2, axis=-1) < obstacles[..., 2] ** 2, axis=-1)

    def dynamics(self, key: Key, state: Array, action: Array) -> Array:
        """``x' = x + dt * max_speed * action`` (deterministic)."""
        del key
        return state + self.dt * self.max_speed * action

    def cost(self, state: Array, action: Array, next_state: Array) -> Array:
        """Eq. (97), ``1e5 p_obs(x_t)``."""
        del action, next_state
        return self.obstacle_weight * self.p_obs(state)

    def terminal_cost(self, state: Array) -> Array:
        """Eq. (98), ``1000 ||x_T - g||^2``."""
        goal = jnp.asarray(self.goal, state.dtype)
        return self.goal_weight * jnp.sum((state - goal) ** 2)

    def success(self, states: Array) -> Array:
        """Ends within ``goal_radius`` of the goal without entering an obstacle."""
        goal = jnp.asarray(self.goal, states.dtype)
        final = jnp.sqrt(jnp.sum((states[-1] - goal) ** 2))
        return (final < self.goal_radius) & ~jnp.any(self.in_collision(states))
