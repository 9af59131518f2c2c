"""A gymnasium environment that only its own reward describes (model-free RL, SMCP).

:class:`~vimpc.tasks.gym_env.GymTask` needs a JAX reward function of every env id,
because its planners evaluate costs in imagination. SAC learns from the rewards the
env reports, and SMCP (Piché et al. 2019, https://arxiv.org/abs/1811.00353, app.
A.5) plans with a *learned* reward; neither needs one. :class:`GymRewardTask` is
such an env: the same action scaling, reset seeding and episode ends as ``GymTask``
(it is stepped by the same :class:`~vimpc.tasks.gym_env.GymEnv`), and no cost.
"""

from __future__ import annotations

import dataclasses
import functools

from vimpc.tasks.base import Task, to_physical
from vimpc.tasks.gym_env import GymEnv, env_info
from vimpc.types import Array, Key


@dataclasses.dataclass(frozen=True)
class GymRewardTask(Task):
    """A gymnasium env as a host plant whose reward is known only to the env.

    Attributes:
        env_id: the gymnasium id, e.g. ``"Pendulum-v1"``.
        episode_length: steps of one episode, also the env's ``TimeLimit`` (None:
            the env's ``max_episode_steps``, else 1000).
        horizon: default planning horizon H (for a planner with a learned model).
        name: the env id.
        state_dim: the observation size.
        action_dim: nu.
        action_low: the env's action lower bounds.
        action_high: the env's action upper bounds.
    """

    is_jax = False
    #: What :class:`GymEnv` reads: the state is the observation, the reward the env's.
    state = "obs"
    uses_env_reward = True
    env_id: str = "Pendulum-v1"
    episode_length: int | None = None
    horizon: int = 30
    name: str = dataclasses.field(init=False, default="")
    state_dim: int = dataclasses.field(init=False, default=0)
    action_dim: int = dataclasses.field(init=False, default=0)
    action_low: tuple[float, ...] = dataclasses.field(init=False, default=())
    action_high: tuple[float, ...] = dataclasses.field(init=False, default=())

    def __post_init__(self):
        info = env_info(self.env_id)  # one-line errors: unknown id, not a Box
        put = functools.partial(object.__setattr__, self)
        if self.episode_length is None:
            put("episode_length", info.max_episode_steps or 1000)
        for label in ("horizon", "episode_length"):
            value = getattr(self, label)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"task.{label} must be an int >= 1, got {value!r}")
        put("name", self.env_id)
        put("state_dim", info.obs_dim)
        put("action_dim", len(info.action_low))
        put("action_low", info.action_low)
        put("action_high", info.action_high)

    def physical_action(self, action: Array) -> Array:
        """Normalised ``action[nu]`` (clipped to ``[-1, 1]``) to the env's units."""
        return to_physical(action, self.action_low, self.action_high)

    def cost(self, state: Array, action: Array, next_state: Array) -> Array:
        """Not known: the reward is the env's (learn it, or use ``gym:ID`` tasks)."""
        raise ValueError(
            f"{self.env_id!r}: this task has no JAX cost (its reward is the env's)"
        )

    def initial_state(self, key: Key) -> Array:
        """Not a JAX task: reset the env of :meth:`make_env`."""
        raise ValueError(
            f"task {self.name!r} is a gymnasium environment; use make_env()"
        )

    def dynamics(self, key: Key, state: Array, action: Array) -> Array:
        """Not a JAX task: the true dynamics are the env's."""
        raise ValueError(
            f"task {self.name!r} is a gymnasium environment; use make_env()"
        )

    def make_env(self) -> GymEnv:
        """The host environment (it reports the env's rewards and episode ends)."""
        return GymEnv(self)


__all__ = ["GymRewardTask"]
