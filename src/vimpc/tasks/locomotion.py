"""MuJoCo locomotion tasks of Okada & Taniguchi 2019, table 3 (app. H).

https://arxiv.org/abs/1907.04202: HalfCheetah, Ant, Hopper and Walker2d from OpenAI
Gym (gymnasium's v5 models here), without the early-termination flags, with the
torque range widened to ``[-action_scale, action_scale]`` (the paper: 5), and with
rewards computed from the state:

* HalfCheetah: ``v_x (1 + sign(cos phi)) / 2 - 0.1 ||a||^2``
* Ant: ``v_x Phi(z, 0.75) - 1e-3 ||a||^2``
* Hopper, Walker2d: ``v_x Phi(z, 1.2) Psi(phi) - 1e-3 ||a||^2``

with ``Phi(z, z_des) = exp(-(z - z_des)^2)`` (eq. 37),
``Psi(phi) = (1 + cos 2 phi) / 2``
(eq. 38), ``a`` the applied torque and ``v_x, phi, z`` read from the next state.

State ``(qpos[drop:], qvel)``: the root x (and y for Ant) are left out, as gymnasium's
observations do, since neither the dynamics nor the rewards depend on them; so nx is
17 / 27 / 11 / 17 where table 3 lists 18 / 28 / 12 / 18. These are host tasks
(``is_jax = False``): the true environment runs in MuJoCo through
:mod:`vimpc.models.mujoco`, while the rewards are JAX functions that the planner uses
with the learned model.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax.numpy as jnp

from vimpc.tasks.base import Task
from vimpc.types import Array, Key


def phi_height(z: Array, z_des: float) -> Array:
    """``Phi(z, z_des) = exp(-(z - z_des)^2)`` (eq. 37)."""
    return jnp.exp(-((z - z_des) ** 2))


def psi_angle(angle: Array) -> Array:
    """``Psi(phi) = (1 + cos(2 phi)) / 2`` (eq. 38)."""
    return 0.5 * (1.0 + jnp.cos(2.0 * angle))


@dataclasses.dataclass(frozen=True)
class Locomotion(Task):
    """A MuJoCo locomotion task (host simulator, JAX reward).

    Attributes:
        action_scale: torque at ``|u| = 1`` (app. H: 5, i.e. the range [-5, 5]).
    """

    is_jax = False
    env_id: ClassVar[str] = ""
    qpos_drop: ClassVar[int] = 1
    nq: ClassVar[int] = 0
    episode_length: int = 1000
    horizon: int = 30
    action_scale: float = 5.0

    @property
    def velocity_index(self) -> int:
        """Index of the root's forward velocity ``v_x`` in the state."""
        return self.nq - self.qpos_drop

    def torque(self, action: Array) -> Array:
        """Applied torque of a normalised action."""
        return self.action_scale * jnp.clip(action, -1.0, 1.0)

    def reward(self, state: Array, action: Array, next_state: Array) -> Array:
        """Table 3's reward of one transition."""
        raise NotImplementedError

    def cost(self, state: Array, action: Array, next_state: Array) -> Array:
        """``-reward`` (costs are minimised)."""
        return -self.reward(state, action, next_state)

    def initial_state(self, key: Key) -> Array:
        """The simulator's start state (host: see :meth:`make_env`)."""
        return jnp.asarray(self.make_env().reset(key))

    def dynamics(self, key: Key, state: Array, action: Array) -> Array:
        """Not a JAX task: the true dynamics run in MuJoCo."""
        raise ValueError(
            f"task {self.name!r} runs in MuJoCo; use make_env() or oracle_model()"
        )

    def success(self, states: Array) -> Array:
        """Locomotion has no success criterion; always False."""
        del states
        return jnp.zeros((), bool)

    def make_env(self):
        """The host environment (gymnasium MuJoCo, no termination, widened torques)."""
        from vimpc.models.mujoco import MujocoEnv

        return MujocoEnv(
            self.env_id, action_scale=self.action_scale, qpos_drop=self.qpos_drop
        )

    def oracle_model(self):
        """The MuJoCo simulator as a batched model (host, ``mujoco.rollout``)."""
        from vimpc.models.mujoco import MujocoModel

        return MujocoModel(self.env_id, self.action_scale, self.qpos_drop)


@dataclasses.dataclass(frozen=True)
class HalfCheetah(Locomotion):
    """HalfCheetah: ``v_x (1 + sign(cos phi)) / 2 - 0.1 ||a||^2`` (table 3)."""

    name = "halfcheetah"
    env_id = "HalfCheetah-v5"
    state_dim = 17
    action_dim = 6
    nq = 9
    horizon: int = 30

    def reward(self, state: Array, action: Array, next_state: Array) -> Array:
        """Forward velocity while upright, minus the torque cost."""
        del state
        vx, angle = next_state[self.velocity_index], next_state[1]
        upright = 0.5 * (1.0 + jnp.sign(jnp.cos(angle)))
        return vx * upright - 0.1 * jnp.sum(self.torque(action) ** 2)


@dataclasses.dataclass(frozen=True)
class Ant(Locomotion):
    """Ant: ``v_x Phi(z, 0.75) - 1e-3 ||a||^2`` (table 3).

    Attributes:
        z_des: the torso height that ``Phi`` rewards (eq. 37).
    """

    name = "ant"
    env_id = "Ant-v5"
    state_dim = 27
    action_dim = 8
    nq = 15
    qpos_drop = 2
    horizon: int = 30
    z_des: float = 0.75

    def reward(self, state: Array, action: Array, next_state: Array) -> Array:
        """Forward velocity at the right height, minus the torque cost."""
        del state
        vx, z = next_state[self.velocity_index], next_state[0]
        return vx * phi_height(z, self.z_des) - 1e-3 * jnp.sum(self.torque(action) ** 2)


@dataclasses.dataclass(frozen=True)
class _Biped(Locomotion):
    """Hopper and Walker2d: forward velocity shaped by height and angle (table 3).

    Attributes:
        z_des: the torso height that ``Phi`` rewards (eq. 37).
    """

    z_des: float = 1.2

    def reward(self, state: Array, action: Array, next_state: Array) -> Array:
        """Forward velocity at the right height and upright, minus the torque cost."""
        del state
        vx, z, angle = next_state[self.velocity_index], next_state[0], next_state[1]
        shaped = vx * phi_height(z, self.z_des) * psi_angle(angle)
        return shaped - 1e-3 * jnp.sum(self.torque(action) ** 2)


@dataclasses.dataclass(frozen=True)
class Hopper(_Biped):
    """Hopper: ``v_x Phi(z, 1.2) Psi(phi) - 1e-3 ||a||^2`` (table 3)."""

    name = "hopper"
    env_id = "Hopper-v5"
    state_dim = 11
    action_dim = 3
    nq = 6
    horizon: int = 60


@dataclasses.dataclass(frozen=True)
class Walker2d(_Biped):
    """Walker2d: ``v_x Phi(z, 1.2) Psi(phi) - 1e-3 ||a||^2`` (table 3)."""

    name = "walker2d"
    env_id = "Walker2d-v5"
    state_dim = 17
    action_dim = 6
    nq = 9
    horizon: int = 45


def halfcheetah(**overrides) -> HalfCheetah:
    """The HalfCheetah task of table 3."""
    return HalfCheetah(**overrides)


def ant(**overrides) -> Ant:
    """The Ant task of table 3."""
    return Ant(**overrides)


def hopper(**overrides) -> Hopper:
    """The Hopper task of table 3."""
    return Hopper(**overrides)


def walker2d(**overrides) -> Walker2d:
    """The Walker2d task of table 3."""
    return Walker2d(**overrides)
