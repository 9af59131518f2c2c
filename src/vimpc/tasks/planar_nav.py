"""Planar navigation through a 4 x 4 grid of obstacles (SV-MPC, sec. 6 and app. K).

Lambert et al., *Stein Variational Model Predictive Control*, CoRL 2020,
https://arxiv.org/abs/2011.07641, fig. 2-3, tables 2, 3 and 6.

A holonomic point robot, state ``x = (p, v) in R^4``, acceleration control
``u in [-50, 50]^2`` (normalised actions times ``max_accel``), explicit Euler with
``dt = 0.015``: ``p' = p + dt v``, ``v' = v + dt (u + w)``, additive noise
``w ~ N(0, 0.1 I)`` in the acceleration channel (table 2). A robot that is inside an
obstacle has crashed: it stays where it is for the rest of the episode. Costs are
eq. (92)-(93) in physical units:
``c = 0.5 ||p - g||^2 + 0.25 ||v||^2 + 0.2 ||u||^2``, ``c_T = 1000 ||p - g||^2 +
0.1 ||v||^2``, with no explicit collision term (``collision_cost`` adds one).

Start ``(-9, -9)``, goal ``(9, 9)``, obstacles centred on the grid ``{-6, -2, 2, 6}^2``
(so the straight line to the goal runs through four of them). The paper gives neither
the layout nor the obstacle shape; both follow the reference code's ``grid_4x4``
preset: axis-aligned squares of side 2.1 at spacing 4 (so straight corridors 1.9
wide with square corners) in an open plane. (A later derivative of that code, DuSt-MPC,
also makes the border cells of its 22 x 22 map obstacles; ``wall=10.8`` gives that
variant, in which overshooting the goal by 1.8 is a crash.)
``obstacle_shape="circle"`` draws discs of the same area (radius 1.2) instead, which
leave wide diagonal gaps at the corridor crossings (docs/tasks.md). Success: the final
position within 1 of the goal and no crash.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp

from vimpc import noise as base_noise
from vimpc.tasks.base import Planar
from vimpc.types import Array, Key

_GRID = (-6.0, -2.0, 2.0, 6.0)


@dataclasses.dataclass(frozen=True)
class PlanarNav(Planar):
    """The SV-MPC planar-navigation task (tables 2-3, eq. 92-93).

    Attributes:
        dt: integration step (s).
        max_accel: acceleration of a unit normalised action (m/s^2).
        noise_var: variance of the additive acceleration noise (table 2: 0.1).
        goal_radius: success radius around the goal.
        w_pos, w_vel, w_ctrl: weights of eq. (92).
        w_pos_terminal, w_vel_terminal: weights of eq. (93).
        collision_cost: cost per step spent in collision (0 in the paper).
        random_start: draw each episode's start position uniformly over the
            free part of ``bounds`` (at rest) instead of ``start``: exploring
            starts for training a value on the whole map (SMCP's SAC); planners
            are evaluated from ``start``.
        obstacles: ``(cx, cy, r)``: a square of half-side ``r`` (or a circle of
            radius ``r`` with ``obstacle_shape="circle"``).
        obstacle_shape: ``"square"`` (the reference map) or ``"circle"``.
        wall: positions with ``|x|`` or ``|y| >= wall`` collide (the map border);
            ``None`` for an open plane.
    """

    name = "planar_nav"
    state_dim = 4
    action_dim = 2
    episode_length: int = 300
    horizon: int = 64
    start: tuple[float, float] = (-9.0, -9.0)
    goal: tuple[float, float] = (9.0, 9.0)
    obstacles: tuple[tuple[float, float, float], ...] = tuple(
        (x, y, 1.05) for y in _GRID for x in _GRID
    )
    obstacle_shape: str = "square"
    wall: float | None = None
    bounds: tuple[float, float] = (-11.0, 11.0)
    dt: float = 0.015
    max_accel: float = 50.0
    noise_var: float = 0.1
    goal_radius: float = 1.0
    w_pos: float = 0.5
    w_vel: float = 0.25
    w_ctrl: float = 0.2
    w_pos_terminal: float = 1000.0
    w_vel_terminal: float = 0.1
    collision_cost: float = 0.0
    random_start: bool = False

    def __post_init__(self):
        if self.obstacle_shape not in ("square", "circle"):
            raise ValueError(
                f"obstacle_shape must be 'square' or 'circle', "
                f"got {self.obstacle_shape!r}"
            )

    def initial_state(self, key: Key) -> Array:
        """At rest at ``start`` (or, with ``random_start``, at a free position)."""
        fixed = jnp.array([*self.start, 0.0, 0.0], jnp.float32)
        if not self.random_start:
            return fixed
        lo, hi = self.bounds
        # 32 candidates, the first outside every obstacle (obstacles and walls
        # cover under 30 % of the box, so all 32 inside has chance < 1e-16).
        candidates = jax.random.uniform(key, (32, 2), jnp.float32, lo, hi)
        free = ~self.in_collision(candidates)
        position = candidates[jnp.argmax(free)]
        return jnp.where(jnp.any(free), fixed.at[:2].set(position), fixed)

    def in_collision(self, position: Array) -> Array:
        """Whether ``position[..., 2]`` lies inside an obstacle (bool ``[...]``)."""
        hit = jnp.zeros(position.shape[:-1], bool)
        if self.obstacles:
            obstacles = jnp.asarray(self.obstacles, position.dtype)
            obstacles = obstacles.reshape((1,) * (position.ndim - 1) + obstacles.shape)
            diff = position[..., None, :] - obstacles[..., :2]
            if self.obstacle_shape == "square":
                inside = jnp.all(jnp.abs(diff) <= obstacles[..., 2:3], axis=-1)
            else:
                inside = jnp.sum(diff**2, axis=-1) < obstacles[..., 2] ** 2
            hit = jnp.any(inside, axis=-1)
        if self.wall is not None:
            hit = hit | jnp.any(jnp.abs(position) >= self.wall, axis=-1)
        return hit

    def _step(self, state: Array, accel: Array) -> Array:
        position, velocity = state[:2], state[2:]
        moved = jnp.concatenate(
            [position + self.dt * velocity, velocity + self.dt * accel]
        )
        # A crash stops all further motion (sec. 6).
        return jnp.where(self.in_collision(position), state, moved)

    def dynamics(self, key: Key, state: Array, action: Array) -> Array:
        """Double integrator with acceleration noise; frozen after a crash."""
        eps = base_noise.normal(key, (2,), state.dtype, generator="threefry")
        noise = math.sqrt(self.noise_var) * eps
        return self._step(state, self.max_accel * action + noise)

    def cost(self, state: Array, action: Array, next_state: Array) -> Array:
        """Eq. (92) at the current state and control (physical units)."""
        del next_state
        goal = jnp.asarray(self.goal, state.dtype)
        accel = self.max_accel * action
        value = (
            self.w_pos * jnp.sum((state[:2] - goal) ** 2)
            + self.w_vel * jnp.sum(state[2:] ** 2)
            + self.w_ctrl * jnp.sum(accel**2)
        )
        if self.collision_cost:
            value = value + self.collision_cost * self.in_collision(state[:2]).astype(
                state.dtype
            )
        return value

    def terminal_cost(self, state: Array) -> Array:
        """Eq. (93)."""
        goal = jnp.asarray(self.goal, state.dtype)
        return self.w_pos_terminal * jnp.sum(
            (state[:2] - goal) ** 2
        ) + self.w_vel_terminal * jnp.sum(state[2:] ** 2)

    def crashed(self, states: Array) -> Array:
        """Whether an episode ``states[T + 1, nx]`` ever entered an obstacle."""
        return jnp.any(self.in_collision(states[:, :2]))

    def success(self, states: Array) -> Array:
        """Final position within ``goal_radius`` of the goal and no crash."""
        goal = jnp.asarray(self.goal, states.dtype)
        final = jnp.sqrt(jnp.sum((states[-1, :2] - goal) ** 2))
        return (final < self.goal_radius) & ~self.crashed(states)
