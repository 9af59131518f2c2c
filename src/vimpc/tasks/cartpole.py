"""Cart-pole swing-up, the standard fast benchmark of PETS.

Chua et al. 2018 (https://arxiv.org/abs/1805.12114), sec. 6: a pole hinged on a cart
starts hanging down and must be swung up and balanced; the reward is
``exp(-||p_tip - (0, L)||^2 / L^2) - 0.01 u^2`` with ``p_tip`` the pole tip and ``L``
the pole length. Here the dynamics are the classic frictionless cart-pole equations
(Barto et al. 1983, as in gym's ``CartPole``) written in JAX, with a continuous force
``F = max_force * u``, ``u`` in ``[-1, 1]``, integrated by semi-implicit Euler with
``substeps`` sub-steps per control step. It is a JAX task, so the oracle planner
uses these very dynamics (Okada & Taniguchi 2019, https://arxiv.org/abs/1907.04202,
use the same learned-model protocol on their MuJoCo tasks).

State ``(x, theta, x_dot, theta_dot)``, ``theta = 0`` upright, ``theta = pi`` down.
Learned models see the features ``(x, sin theta, cos theta, x_dot, theta_dot)``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from vimpc.tasks.base import Task
from vimpc.types import Array, Key


@dataclasses.dataclass(frozen=True)
class CartpoleSwingup(Task):
    """Cart-pole swing-up (PETS benchmark).

    Attributes:
        dt: control period in seconds.
        substeps: Euler sub-steps per control step.
        cart_mass: kg.
        pole_mass: kg.
        pole_length: L, full length of the (uniform) pole in metres.
        max_force: N, force at ``|u| = 1``.
        gravity: m/s^2.
        action_cost: weight of ``u^2`` (normalised action).
        init_noise: std of the initial state around hanging down at rest.
        success_reward: an episode succeeds if its last quarter averages above this.
    """

    name = "cartpole_swingup"
    state_dim = 4
    action_dim = 1
    episode_length: int = 200
    horizon: int = 20
    dt: float = 0.05
    substeps: int = 5
    cart_mass: float = 1.0
    pole_mass: float = 0.1
    pole_length: float = 0.6
    max_force: float = 10.0
    gravity: float = 9.8
    action_cost: float = 0.01
    init_noise: float = 0.01
    success_reward: float = 0.8

    def initial_state(self, key: Key) -> Array:
        """Hanging down at rest plus ``init_noise``."""
        noise = self.init_noise * jax.random.normal(key, (4,), jnp.float32)
        return jnp.array([0.0, jnp.pi, 0.0, 0.0], jnp.float32) + noise

    def _derivatives(self, state: Array, force: Array) -> tuple[Array, Array]:
        # Gym's cart-pole with theta from upright (clockwise positive), half-length l.
        _, theta, _, theta_dot = state
        total = self.cart_mass + self.pole_mass
        half = 0.5 * self.pole_length
        sin, cos = jnp.sin(theta), jnp.cos(theta)
        temp = (force + self.pole_mass * half * theta_dot**2 * sin) / total
        theta_acc = (self.gravity * sin - cos * temp) / (
            half * (4.0 / 3.0 - self.pole_mass * cos**2 / total)
        )
        x_acc = temp - self.pole_mass * half * theta_acc * cos / total
        return x_acc, theta_acc

    def dynamics(self, key: Key, state: Array, action: Array) -> Array:
        """One control step of ``dt`` (semi-implicit Euler, ``substeps`` sub-steps)."""
        del key
        force = self.max_force * jnp.clip(action[0], -1.0, 1.0)
        h = self.dt / self.substeps

        def sub(s, _):
            x_acc, theta_acc = self._derivatives(s, force)
            vel = s[2:] + h * jnp.stack([x_acc, theta_acc])
            pos = s[:2] + h * vel
            return jnp.concatenate([pos, vel]), None

        state, _ = jax.lax.scan(sub, state, None, length=self.substeps)
        return state

    def tip(self, state: Array) -> Array:
        """Pole-tip position ``(x + L sin theta, L cos theta)``."""
        return jnp.stack(
            [
                state[0] + self.pole_length * jnp.sin(state[1]),
                self.pole_length * jnp.cos(state[1]),
            ]
        )

    def reward(self, state: Array, action: Array, next_state: Array) -> Array:
        """PETS's reward ``exp(-||tip - (0, L)||^2 / L^2) - 0.01 u^2`` (next state)."""
        del state
        target = jnp.asarray([0.0, self.pole_length], next_state.dtype)
        dist2 = jnp.sum((self.tip(next_state) - target) ** 2)
        return jnp.exp(-dist2 / self.pole_length**2) - self.action_cost * jnp.sum(
            action**2
        )

    def cost(self, state: Array, action: Array, next_state: Array) -> Array:
        """``-reward`` (costs are minimised)."""
        return -self.reward(state, action, next_state)

    def success(self, states: Array) -> Array:
        """Pole up: the last quarter's mean tip reward exceeds ``success_reward``."""
        tail = states[-max(1, states.shape[0] // 4) :]
        target = jnp.asarray([0.0, self.pole_length], states.dtype)
        dist2 = jnp.sum((jax.vmap(self.tip)(tail) - target[None]) ** 2, axis=-1)
        return jnp.mean(jnp.exp(-dist2 / self.pole_length**2)) > self.success_reward

    @staticmethod
    def model_features(state: Array) -> Array:
        """Learned-model features ``(x, sin theta, cos theta, x_dot, theta_dot)``."""
        return jnp.stack(
            [state[0], jnp.sin(state[1]), jnp.cos(state[1]), state[2], state[3]]
        )


def cartpole_swingup(**overrides) -> CartpoleSwingup:
    """The cart-pole swing-up task with field overrides."""
    return CartpoleSwingup(**overrides)
