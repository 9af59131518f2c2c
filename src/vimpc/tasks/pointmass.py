"""2-D point-mass tasks with several optimal routes.

* ``pointmass_obstacles``: the toy of Okada & Taniguchi 2019, fig. 1
  (https://arxiv.org/abs/1907.04202): a point on the plane moved by ``a = (dx, dy)``
  with ``||a|| <= 0.05`` from (0, 0) to (1, 1) past circular obstacles that leave
  several good routes.
* ``pointmass_wall``: the toy of Piché et al. 2019, sec. 4.1
  (https://arxiv.org/abs/1811.00353): the square [0, 1]^2, start (0, 0.5), goal
  (1, 0.5), a partial wall in the centre, reward
  ``r = 1 - ||s' - g||^2 / ||s - g||^2``.

State ``(x, y, collided)``: a move that would enter an obstacle (or cross the wall) is
blocked, the point stays where it is and ``collided`` becomes 1 for the rest of the
episode. Success is reaching the goal without a collision.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from vimpc.tasks.base import Planar
from vimpc.types import Array, Key


def _sq_norm(vector: Array) -> Array:
    """``sum(vector**2)`` of a plane vector ``[2]``, as one add.

    ``jnp.sum`` to within one rounding (XLA may contract a multiply-add); under
    ``vmap`` its reduction over the short axis of ``[N, 2]`` runs several times
    slower on XLA CPU than the add (docs/speed.md).
    """
    return vector[0] ** 2 + vector[1] ** 2


def _displacement(action: Array, max_step: float) -> Array:
    # Normalised controls in [-1, 1]^2 map to the disc of radius max_step: the square
    # is scaled, then projected radially onto the disc.
    delta = max_step * action
    norm = jnp.sqrt(_sq_norm(delta) + 1e-12)
    return delta * jnp.minimum(1.0, max_step / norm)


@dataclasses.dataclass(frozen=True)
class PointmassObstacles(Planar):
    """Okada & Taniguchi 2019, fig. 1: a point mass among circular obstacles.

    Attributes:
        max_step: the largest displacement per step, ``||a|| <= 0.05``.
        goal_radius: success if the final position is this close to the goal.
        collision_cost: cost of every step spent after a collision.
    """

    name = "pointmass_obstacles"
    state_dim = 3
    action_dim = 2
    episode_length: int = 60
    horizon: int = 40
    start: tuple[float, float] = (0.0, 0.0)
    goal: tuple[float, float] = (1.0, 1.0)
    obstacles: tuple[tuple[float, float, float], ...] = (
        (0.52, 0.48, 0.2),
        (0.15, 0.85, 0.1),
        (0.85, 0.15, 0.1),
    )
    bounds: tuple[float, float] = (-0.2, 1.2)
    max_step: float = 0.05
    goal_radius: float = 0.1
    collision_cost: float = 10.0

    def initial_state(self, key: Key) -> Array:
        """Start at ``start``, no collision."""
        del key
        return jnp.array([*self.start, 0.0], jnp.float32)

    def _blocked(self, position: Array) -> Array:
        if not self.obstacles:
            return jnp.zeros((), bool)
        obstacles = jnp.asarray(self.obstacles, position.dtype)
        dist2 = jnp.sum((position[None] - obstacles[:, :2]) ** 2, axis=-1)
        return jnp.any(dist2 < obstacles[:, 2] ** 2)

    def dynamics(self, key: Key, state: Array, action: Array) -> Array:
        """Move by the clipped displacement unless it enters an obstacle."""
        del key
        position = state[:2] + _displacement(action, self.max_step)
        # The step (0.05) is far below the radii (>= 0.12), so checking the end point
        # cannot miss an obstacle crossed mid-step.
        blocked = self._blocked(position) | (state[2] > 0.5)
        position = jnp.where(blocked, state[:2], position)
        collided = jnp.maximum(state[2], blocked.astype(state.dtype))
        return jnp.concatenate([position, collided[None]])

    def cost(self, state: Array, action: Array, next_state: Array) -> Array:
        """Squared distance to the goal plus a penalty after a collision."""
        del state, action
        goal = jnp.asarray(self.goal, next_state.dtype)
        dist2 = _sq_norm(next_state[:2] - goal)
        return dist2 + self.collision_cost * next_state[2]

    def success(self, states: Array) -> Array:
        """Final position within ``goal_radius`` of the goal and no collision."""
        goal = jnp.asarray(self.goal, states.dtype)
        final = jnp.sqrt(jnp.sum((states[-1, :2] - goal) ** 2))
        return (final < self.goal_radius) & (states[-1, 2] < 0.5)


@dataclasses.dataclass(frozen=True)
class PointmassWall(Planar):
    """Piché et al. 2019, sec. 4.1: go around a partial wall in the unit square.

    Attributes:
        max_step: the largest displacement per step.
        wall_x: the wall's abscissa.
        wall_y: ``(y_lo, y_hi)``, the wall's extent; the gaps above and below are open.
        goal_radius: success if the final position is this close to the goal.
        goal_tolerance: a move that ends this close to the goal reaches it: the
            point snaps onto the goal and stays there (reaching the goal ends the
            task). The paper's reward is 0/0 at the goal; why the goal absorbs
            is in docs/tuning.md. ``0`` disables it.
    """

    name = "pointmass_wall"
    state_dim = 3
    action_dim = 2
    episode_length: int = 50
    horizon: int = 30
    start: tuple[float, float] = (0.0, 0.5)
    goal: tuple[float, float] = (1.0, 0.5)
    bounds: tuple[float, float] = (0.0, 1.0)
    max_step: float = 0.05
    wall_x: float = 0.5
    wall_y: tuple[float, float] = (0.2, 0.8)
    goal_radius: float = 0.1
    goal_tolerance: float = 0.05

    def initial_state(self, key: Key) -> Array:
        """Start at ``start``, no collision."""
        del key
        return jnp.array([*self.start, 0.0], jnp.float32)

    def dynamics(self, key: Key, state: Array, action: Array) -> Array:
        """Move inside the square; a move crossing the wall is blocked; the goal absorbs."""
        del key
        old = state[:2]
        new = jnp.clip(old + _displacement(action, self.max_step), 0.0, 1.0)
        dx = new[0] - old[0]
        crosses = (old[0] - self.wall_x) * (new[0] - self.wall_x) <= 0.0
        frac = jnp.where(
            jnp.abs(dx) > 0,
            (self.wall_x - old[0]) / jnp.where(jnp.abs(dx) > 0, dx, 1.0),
            0.0,
        )
        y_cross = old[1] + frac * (new[1] - old[1])
        hits = (
            crosses
            & (jnp.abs(dx) > 0)
            & (y_cross >= self.wall_y[0])
            & (y_cross <= self.wall_y[1])
        )
        position = jnp.where(hits, old, new)
        if self.goal_tolerance > 0:
            goal = jnp.asarray(self.goal, state.dtype)
            arrived = _sq_norm(position - goal) <= self.goal_tolerance**2
            at_goal = jnp.all(old == goal)
            position = jnp.where(arrived | at_goal, goal, position)
        collided = jnp.maximum(state[2], hits.astype(state.dtype))
        return jnp.concatenate([position, collided[None]])

    def cost(self, state: Array, action: Array, next_state: Array) -> Array:
        """``-r`` with ``r = 1 - ||s' - g||^2 / ||s - g||^2`` (Piché et al., sec. 4.1).

        At the goal (0/0) the reward is 0: the absorbed point no longer moves. With
        ``goal_tolerance = 0`` a floor of 1e-4 on ``||s - g||^2`` keeps it finite.
        """
        del action
        goal = jnp.asarray(self.goal, state.dtype)
        before = _sq_norm(state[:2] - goal)
        after = _sq_norm(next_state[:2] - goal)
        ratio = jnp.where(
            before > 0.0, after / jnp.maximum(before, 1e-4), jnp.ones_like(before)
        )
        return ratio - 1.0

    def success(self, states: Array) -> Array:
        """Final position within ``goal_radius`` of the goal and no wall contact."""
        goal = jnp.asarray(self.goal, states.dtype)
        final = jnp.sqrt(jnp.sum((states[-1, :2] - goal) ** 2))
        return (final < self.goal_radius) & (states[-1, 2] < 0.5)

    def route_points(self) -> tuple[tuple[float, float], ...]:
        """The wall's centre: above and below it are the two routes."""
        return ((self.wall_x, 0.5 * (self.wall_y[0] + self.wall_y[1])),)

    def route_names(self) -> dict[str, str]:
        """Travelling +x, passing the wall's centre on the left is going above it."""
        return {"L": "above", "R": "below"}
