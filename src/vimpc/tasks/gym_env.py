"""Gymnasium environments as the plant of ``vimpc run`` and ``vimpc train``.

An environment id (``Pendulum-v1``, ``InvertedPendulum-v5``, ...) becomes a host
task (``is_jax = False``, like :mod:`vimpc.tasks.locomotion`): :class:`GymTask`
describes the problem for the planners (state layout, normalised actions, a JAX cost
of one transition, termination) and :class:`GymEnv` steps the real environment.
``make_task("gym:ID")`` and the CLI's ``--env ID`` build one. The conventions are in
``docs/gym.md``:

* **Actions.** Planners work in ``u`` in ``[-1, 1]`` per axis; the env receives
  ``low + (u + 1) / 2 (high - low)`` with ``[low, high]`` its ``Box`` action space,
  so ``-1`` is ``low`` and ``+1`` is ``high`` exactly (as brax and MJPC scale
  controls to actuator ranges).
* **State.** With ``state="obs"`` (the default, and what a learned model plans
  with) the state is the observation vector. With ``state="qpos_qvel"`` (MuJoCo
  envs only) it is ``(qpos, qvel)`` read from ``env.unwrapped.data``, and the true
  simulator (batched ``mujoco.rollout``, :mod:`vimpc.models.mujoco`) is the model.
* **Rewards.** The env's own reward is what episodes record (the MBRL returns and
  ``vimpc run``'s costs). Planning needs the reward as a JAX function of
  ``(obs, action, next_obs)`` (mbrl-lib ``reward_fns.py``, STYLE.md section 10):
  :data:`ENV_SPECS` has them for the env ids it lists; for any other id a
  ``cost_fn`` must be given, and then the episodes record ``-cost_fn`` instead.
* **Termination.** Env episodes stop when the env terminates or truncates (the
  ``TimeLimit`` is set to ``episode_length``). In planning, a transition that the
  spec's termination function flags ends the rollout: later steps cost nothing, as
  in mbrl-lib's ``ModelEnv``.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from vimpc.models.analytic import AnalyticModel
from vimpc.models.horizon import offers_simulate, simulate
from vimpc.rollout import ModelProblem
from vimpc.tasks.base import Task, to_normalised, to_physical
from vimpc.types import CONTROL_HIGH, CONTROL_LOW, Array, Key

#: ``make_task(GYM_PREFIX + env_id)`` builds a :class:`GymTask`.
GYM_PREFIX = "gym:"
#: Values of :attr:`GymTask.state`.
STATES = ("obs", "qpos_qvel")
_INSTALL = "pip install 'gymnasium[mujoco]' (or vimpc[mujoco])"

RewardFn = Callable[[Array, Array, Array], Array]
TerminationFn = Callable[[Array, Array, Array], Array]
DynamicsFn = Callable[[Array, Array], Array]
TerminalFn = Callable[[Array], Array]


class EnvSpec(NamedTuple):
    """What vimpc knows about one env id, as JAX functions of one transition.

    Attributes:
        reward_fn: ``(obs[nx], action[nu], next_obs[nx]) -> reward``, the action in
            the env's units; equal to the env's own reward.
        termination_fn: ``(obs, action, next_obs) -> bool``, the env's
            ``terminated``, or None for an env that never terminates.
        dynamics_fn: ``(obs, action) -> next_obs``, a JAX replica of the env's
            dynamics that ``vimpc run`` plans with, or None (MuJoCo envs plan with
            the simulator).
        horizon: default planning horizon H (steps).
        terminal_fn: ``(obs) -> cost`` of the last planned observation, or None
            (0). Not part of the env's reward: a value heuristic for rewards that
            say nothing about the state a plan ends in.
    """

    reward_fn: RewardFn
    termination_fn: TerminationFn | None = None
    dynamics_fn: DynamicsFn | None = None
    horizon: int = 30
    terminal_fn: TerminalFn | None = None


# Pendulum-v1 (gymnasium/envs/classic_control/pendulum.py): g = 10, m = l = 1,
# dt = 0.05, |theta_dot| <= 8, torque in [-2, 2]; obs = (cos, sin, theta_dot).
_PENDULUM_DT = 0.05


def pendulum_reward(obs: Array, action: Array, next_obs: Array) -> Array:
    """Pendulum-v1's reward, ``-(theta^2 + 0.1 theta_dot^2 + 0.001 u^2)``.

    Of the state before the step, ``theta = atan2(sin, cos)`` in ``(-pi, pi]`` (the
    env's ``angle_normalize``) and ``u`` the torque clipped to ``[-2, 2]``.
    """
    del next_obs
    theta = jnp.arctan2(obs[1], obs[0])
    torque = jnp.clip(action[0], -2.0, 2.0)
    return -(theta**2 + 0.1 * obs[2] ** 2 + 0.001 * torque**2)


def pendulum_dynamics(obs: Array, action: Array) -> Array:
    """Pendulum-v1's semi-implicit Euler step on the observation."""
    theta = jnp.arctan2(obs[1], obs[0])
    torque = jnp.clip(action[0], -2.0, 2.0)
    # 3 g / (2 l) = 15 and 3 / (m l^2) = 3 with g = 10, m = l = 1.
    theta_dot = obs[2] + (15.0 * obs[1] + 3.0 * torque) * _PENDULUM_DT
    theta_dot = jnp.clip(theta_dot, -8.0, 8.0)
    theta = theta + theta_dot * _PENDULUM_DT
    return jnp.stack([jnp.cos(theta), jnp.sin(theta), theta_dot])


def inverted_pendulum_termination(obs: Array, action: Array, next_obs: Array) -> Array:
    """InvertedPendulum-v5 terminates when the pole leaves ``|angle| <= 0.2`` rad.

    ``obs = (cart x, pole angle, cart v, pole angular velocity)``; a non-finite
    observation also terminates.
    """
    del obs, action
    return ~jnp.all(jnp.isfinite(next_obs)) | (jnp.abs(next_obs[1]) > 0.2)


def inverted_pendulum_reward(obs: Array, action: Array, next_obs: Array) -> Array:
    """InvertedPendulum-v5's alive reward: 1 unless the step terminates (v5)."""
    done = inverted_pendulum_termination(obs, action, next_obs)
    return jnp.where(done, 0.0, 1.0).astype(next_obs.dtype)


def inverted_pendulum_terminal(obs: Array) -> Array:
    """``1 - exp(-d^2)`` in ``[0, 1)``, ``d^2 = x^2 + (angle / 0.2)^2 + 0.1 (v^2 + w^2)``.

    The alive reward is the same for every sequence that survives the horizon, so a
    plan may end anywhere short of termination (at the rail, falling), and the next
    plans cannot recover. This terminal cost prefers plans that end near rest in
    the middle of the rail; it stays below one step's reward, so a sequence that
    survives longer always costs less.
    """
    x, angle, velocity, angular_velocity = obs[0], obs[1], obs[2], obs[3]
    spread = x**2 + (angle / 0.2) ** 2 + 0.1 * (velocity**2 + angular_velocity**2)
    return 1.0 - jnp.exp(-spread)


ENV_SPECS: dict[str, EnvSpec] = {
    "Pendulum-v1": EnvSpec(
        reward_fn=pendulum_reward, dynamics_fn=pendulum_dynamics, horizon=30
    ),
    "InvertedPendulum-v5": EnvSpec(
        reward_fn=inverted_pendulum_reward,
        termination_fn=inverted_pendulum_termination,
        horizon=30,
        terminal_fn=inverted_pendulum_terminal,
    ),
}


class EnvInfo(NamedTuple):
    """Static facts of an env id, read once from a made env.

    Attributes:
        obs_dim: observation size.
        action_low: ``Box`` lower bounds.
        action_high: ``Box`` upper bounds.
        max_episode_steps: the env's ``TimeLimit`` (None without one).
        is_mujoco: a gymnasium MuJoCo env (``env.unwrapped.data`` exists).
        qpos_qvel_dim: ``nq + nv`` for MuJoCo envs, else 0.
        skipped_qpos: leading ``qpos`` entries the observation leaves out, when the
            observation is exactly ``(qpos[skipped:], qvel)``; else None.
    """

    obs_dim: int
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    max_episode_steps: int | None
    is_mujoco: bool
    qpos_qvel_dim: int
    skipped_qpos: int | None


def _gymnasium(env_id: str):
    try:
        import gymnasium
    except ImportError:
        raise ValueError(f"--env {env_id!r} needs gymnasium: {_INSTALL}") from None
    return gymnasium


def _check_registered(env_id: str) -> None:
    """Raise one ValueError line unless gymnasium has ``env_id`` (no env is made)."""
    gym = _gymnasium(env_id)
    try:
        gym.spec(env_id)
    except gym.error.Error as err:
        raise ValueError(
            f"unknown gymnasium environment {env_id!r}: {str(err).strip()}"
        ) from None


def _make(env_id: str, **kwargs):
    """``gym.make`` with every failure as one ValueError line."""
    gym = _gymnasium(env_id)
    try:
        return gym.make(env_id, **kwargs)
    except gym.error.DependencyNotInstalled as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else ""
        raise ValueError(
            f"gymnasium environment {env_id!r} needs a package that is not "
            f"installed ({first}); {_INSTALL}"
        ) from None
    except gym.error.Error as err:
        raise ValueError(
            f"unknown gymnasium environment {env_id!r}: {str(err).strip()}"
        ) from None
    except ImportError as err:
        raise ValueError(
            f"gymnasium environment {env_id!r} needs {err.name or 'a package'}: "
            f"{_INSTALL}"
        ) from None


@functools.lru_cache(maxsize=32)
def env_info(env_id: str) -> EnvInfo:
    """Static facts of ``env_id`` (one ``gym.make``, cached).

    Raises:
        ValueError: an unknown id, gymnasium or mujoco missing, or an env whose
            spaces are not flat ``Box``es.
    """
    env = _make(env_id)
    try:
        action_space, obs_space = env.action_space, env.observation_space
        for label, space in (("action", action_space), ("observation", obs_space)):
            if type(space).__name__ != "Box" or len(space.shape) != 1:
                raise ValueError(
                    f"gymnasium environment {env_id!r}: vimpc needs a 1-D Box "
                    f"{label} space, got {space}"
                )
        low = np.asarray(action_space.low, np.float64)
        high = np.asarray(action_space.high, np.float64)
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ValueError(
                f"gymnasium environment {env_id!r}: the action space must be "
                f"bounded to be scaled to [-1, 1], got {action_space}"
            )
        raw = env.unwrapped
        is_mujoco = hasattr(raw, "data") and hasattr(raw, "frame_skip")
        dim, skipped = 0, None
        if is_mujoco:
            dim = int(raw.model.nq + raw.model.nv)
            parts = dict(getattr(raw, "observation_structure", {}) or {})
            extra = set(parts) - {"skipped_qpos", "qpos", "qvel"}
            skip = int(parts.get("skipped_qpos", 0))
            if (
                not extra
                and parts.get("qpos") == raw.model.nq - skip
                and parts.get("qvel") == raw.model.nv
            ):
                skipped = skip
        spec = env.spec
        return EnvInfo(
            obs_dim=int(obs_space.shape[0]),
            action_low=tuple(low.tolist()),
            action_high=tuple(high.tolist()),
            max_episode_steps=None if spec is None else spec.max_episode_steps,
            is_mujoco=is_mujoco,
            qpos_qvel_dim=dim,
            skipped_qpos=skipped,
        )
    finally:
        env.close()


def _load_cost(spec: str) -> Callable:
    from vimpc._loading import load_attribute

    _, fn = load_attribute(spec, "cost", callable)
    if not callable(fn):
        raise ValueError(f"cost {spec!r} is a {type(fn).__name__}, not a function")
    return fn


@dataclasses.dataclass(frozen=True)
class GymTask(Task):
    """A gymnasium environment as a task (host plant, JAX cost).

    Attributes:
        env_id: the gymnasium id, e.g. ``"InvertedPendulum-v5"``.
        horizon: default planning horizon H (None: the spec's, else 30).
        episode_length: closed-loop steps T, also the env's ``TimeLimit`` (None:
            the env's ``max_episode_steps``).
        state: ``"obs"`` (the observation) or ``"qpos_qvel"`` (MuJoCo envs:
            ``(qpos, qvel)`` and the true simulator as the oracle model).
        cost_fn: ``(state, action, next_state) -> cost`` with the action in the
            env's units, or a ``"MODULE:NAME"`` reference to one; None uses the
            spec's ``-reward``. Given, it is also what episodes record.
        name: the env id (reported as ``task``).
        state_dim: nx.
        action_dim: nu.
        action_low: the env's action lower bounds.
        action_high: the env's action upper bounds.
    """

    is_jax = False
    env_id: str = "Pendulum-v1"
    horizon: int | None = None
    episode_length: int | None = None
    state: str = "obs"
    cost_fn: Callable | str | None = None
    name: str = dataclasses.field(init=False, default="")
    state_dim: int = dataclasses.field(init=False, default=0)
    action_dim: int = dataclasses.field(init=False, default=0)
    action_low: tuple[float, ...] = dataclasses.field(init=False, default=())
    action_high: tuple[float, ...] = dataclasses.field(init=False, default=())

    def __post_init__(self):
        spec = ENV_SPECS.get(self.env_id)
        put = functools.partial(object.__setattr__, self)
        if isinstance(self.cost_fn, str):
            put("cost_fn", _load_cost(self.cost_fn))
        if self.cost_fn is None and spec is None:
            # Checked before the env is made (making some prints MuJoCo warnings).
            _check_registered(self.env_id)
            raise ValueError(
                f"no reward function for {self.env_id!r}: vimpc has them for "
                f"{', '.join(sorted(ENV_SPECS))}; give one as --set "
                "task.cost_fn=MODULE:NAME (a JAX cost of (state, action, next_state))"
            )
        info = env_info(self.env_id)
        if self.state not in STATES:
            raise ValueError(
                f"task.state must be one of {', '.join(STATES)}, got {self.state!r}"
            )
        if self.state == "qpos_qvel" and not info.is_mujoco:
            raise ValueError(
                f"{self.env_id!r} is not a MuJoCo environment: task.state=qpos_qvel "
                "needs one (use task.state=obs)"
            )
        if (
            self.cost_fn is None
            and self.state == "qpos_qvel"
            and info.skipped_qpos is None
        ):
            raise ValueError(
                f"{self.env_id!r}: its observation is not (qpos, qvel), so the "
                "reward of its observations cannot be computed from task.state="
                "qpos_qvel; give task.cost_fn=MODULE:NAME"
            )
        if self.horizon is None:
            put("horizon", spec.horizon if spec is not None else 30)
        if self.episode_length is None:
            put("episode_length", info.max_episode_steps or 1000)
        for label in ("horizon", "episode_length"):
            value = getattr(self, label)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"task.{label} must be an int >= 1, got {value!r}")
        put("name", self.env_id)
        put("state_dim", info.obs_dim if self.state == "obs" else info.qpos_qvel_dim)
        put("action_dim", len(info.action_low))
        put("action_low", info.action_low)
        put("action_high", info.action_high)

    @property
    def spec(self) -> EnvSpec | None:
        """The env's :class:`EnvSpec`, or None for an id vimpc has no spec of."""
        return ENV_SPECS.get(self.env_id)

    @property
    def uses_env_reward(self) -> bool:
        """Whether episodes record the env's reward (no ``cost_fn`` given)."""
        return self.cost_fn is None

    @property
    def is_terminating(self) -> bool:
        """Whether planning rollouts stop at the spec's termination."""
        return self.cost_fn is None and self.spec.termination_fn is not None

    def physical_action(self, action: Array) -> Array:
        """Normalised ``action[nu]`` (clipped to ``[-1, 1]``) to the env's units."""
        return to_physical(action, self.action_low, self.action_high)

    def normalised_action(self, action: Array) -> Array:
        """The env's ``action[nu]`` to normalised units (inverse, not clipped)."""
        return to_normalised(action, self.action_low, self.action_high)

    def observation(self, state: Array) -> Array:
        """The observation ``[obs_dim]`` of a state ``[nx]``."""
        if self.state == "obs":
            return state
        return state[env_info(self.env_id).skipped_qpos :]

    def reward(self, state: Array, action: Array, next_state: Array) -> Array:
        """The reward of one transition; ``action[nu]`` normalised."""
        return -self.cost(state, action, next_state)

    def cost(self, state: Array, action: Array, next_state: Array) -> Array:
        """``cost_fn``, or the spec's ``-reward``; ``action[nu]`` normalised."""
        physical = self.physical_action(action)
        if self.cost_fn is not None:
            return jnp.reshape(self.cost_fn(state, physical, next_state), ())
        reward = self.spec.reward_fn(
            self.observation(state), physical, self.observation(next_state)
        )
        return -jnp.reshape(reward, ()).astype(state.dtype)

    def terminal_cost(self, state: Array) -> Array:
        """The spec's terminal cost of the last planned state (0 without one)."""
        if self.cost_fn is not None or self.spec.terminal_fn is None:
            return jnp.zeros((), state.dtype)
        cost = self.spec.terminal_fn(self.observation(state))
        return jnp.reshape(cost, ()).astype(state.dtype)

    def terminated(self, state: Array, action: Array, next_state: Array) -> Array:
        """The spec's termination of one transition (bool scalar; False without)."""
        if not self.is_terminating:
            return jnp.zeros((), bool)
        done = self.spec.termination_fn(
            self.observation(state),
            self.physical_action(action),
            self.observation(next_state),
        )
        return jnp.reshape(done, ()).astype(bool)

    def initial_state(self, key: Key) -> Array:
        """A reset state of a fresh env, seeded from ``key``."""
        env = self.make_env()
        try:
            return jnp.asarray(env.reset(key))
        finally:
            env.close()

    def dynamics(self, key: Key, state: Array, action: Array) -> Array:
        """Not a JAX task: the true dynamics are the env's."""
        raise ValueError(
            f"task {self.name!r} is a gymnasium environment; use make_env() or "
            "oracle_model()"
        )

    def make_env(self) -> GymEnv:
        """The host environment."""
        return GymEnv(self)

    def oracle_model(self) -> Any:
        """The env's own model: the MuJoCo simulator, or the spec's JAX replica.

        Raises:
            ValueError: an env with neither (plan with a learned model instead).
        """
        info = env_info(self.env_id)
        if self.state == "qpos_qvel":
            return _ScaledMujocoModel(
                env_id=self.env_id,
                action_low=self.action_low,
                action_high=self.action_high,
            )
        spec = self.spec
        if spec is not None and spec.dynamics_fn is not None:
            return AnalyticModel(self._replica_step)
        hint = " (or task.state=qpos_qvel for its simulator)" if info.is_mujoco else ""
        raise ValueError(
            f"{self.env_id!r} has no model to plan with: vimpc has JAX dynamics for "
            f"{', '.join(k for k, v in sorted(ENV_SPECS.items()) if v.dynamics_fn)}; "
            f"learn one with 'vimpc train --env {self.env_id}'{hint}"
        )

    def _replica_step(self, key: Key, state: Array, action: Array) -> Array:
        del key
        return self.spec.dynamics_fn(state, self.physical_action(action)).astype(
            state.dtype
        )

    def problem(
        self, state: Array, *, model: Any = None, rollouts_per_sample: int = 1
    ) -> ModelProblem:
        """A planning problem from ``state`` with ``model`` (default: the oracle).

        With a termination function the problem's state is ``state`` plus an alive
        flag: a rollout's steps after its first terminating transition cost 0.
        """
        model = self.oracle_model() if model is None else model
        if not self.is_terminating:
            return super().problem(
                state, model=model, rollouts_per_sample=rollouts_per_sample
            )
        alive = jnp.ones((1,), state.dtype)
        return ModelProblem(
            model=_Absorbing(model, self.terminated),
            state=jnp.concatenate([state, alive]),
            cost_fn=self._alive_cost,
            terminal_fn=self._alive_terminal,
            rollouts_per_sample=rollouts_per_sample,
            action_dim=self.action_dim,
        )

    def _alive_cost(self, state: Array, action: Array, next_state: Array) -> Array:
        cost = self.cost(state[:-1], action, next_state[:-1])
        # where, not a product: a diverged learned rollout may be NaN after it ends.
        return jnp.where(state[-1] > 0, cost, jnp.zeros_like(cost))

    def _alive_terminal(self, state: Array) -> Array:
        cost = self.terminal_cost(state[:-1])
        return jnp.where(state[-1] > 0, cost, jnp.zeros_like(cost))


class _Absorbing(eqx.Module):
    """A batched model whose last state entry is an alive flag (1, then 0 forever)."""

    model: Any
    terminated: TerminationFn = eqx.field(static=True)

    def init_rollout(self, key: Key, num_rows: int) -> Any:
        return self.model.init_rollout(key, num_rows)

    def init_step(self, key: Key, num_rows: int) -> Any:
        return self.model.init_step(key, num_rows)

    def step(self, key: Key, rollout_state: Any, states: Array, actions: Array):
        inner, alive = states[:, :-1], states[:, -1]
        next_inner = self.model.step(key, rollout_state, inner, actions)
        done = jax.vmap(self.terminated)(inner, actions, next_inner)
        next_alive = jnp.where(done, jnp.zeros_like(alive), alive)
        return jnp.concatenate([next_inner, next_alive[:, None]], axis=1)

    @property
    def simulate(self):
        """The whole-horizon hook where the wrapped model has one, else None."""
        return self._simulate if offers_simulate(self.model) else None

    def _simulate(self, keys: Array, rollout_state: Any, states: Array, actions: Array):
        inner, alive = states[:, :-1], states[:, -1]
        traj = simulate(self.model, keys, rollout_state, inner, actions)  # [R, H, nx]
        before = jnp.concatenate([inner[:, None], traj[:, :-1]], axis=1)
        done = jax.vmap(jax.vmap(self.terminated))(before, actions, traj)
        # As step() does one step at a time: 0 from the first terminating step on.
        ended = jax.lax.cummax(done.astype(jnp.int32), axis=1) > 0
        next_alive = jnp.where(ended, jnp.zeros_like(alive)[:, None], alive[:, None])
        return jnp.concatenate([traj, next_alive[..., None]], axis=-1)


class _ScaledMujocoModel(eqx.Module):
    """The MuJoCo simulator on ``(qpos, qvel)``, actions mapped to ``[low, high]``."""

    env_id: str = eqx.field(static=True)
    action_low: tuple[float, ...] = eqx.field(static=True)
    action_high: tuple[float, ...] = eqx.field(static=True)

    def init_rollout(self, key: Key, num_rows: int) -> None:
        del key, num_rows
        return None

    # Nothing per row either, for sequential steps.
    init_step = init_rollout

    def _inner(self, actions: Array) -> tuple[Any, Array]:
        # MujocoModel applies scale * u: give it u = physical / scale in [-1, 1].
        from vimpc.models.mujoco import MujocoModel

        lead = (1,) * (actions.ndim - 1)  # [R, nu] or [R, H, nu]
        low = jnp.asarray(self.action_low, actions.dtype).reshape(lead + (-1,))
        high = jnp.asarray(self.action_high, actions.dtype).reshape(lead + (-1,))
        scale = max(max(abs(v) for v in self.action_low + self.action_high), 1e-12)
        fraction = 0.5 * (jnp.clip(actions, CONTROL_LOW, CONTROL_HIGH) + 1.0)
        physical = low * (1.0 - fraction) + high * fraction
        return MujocoModel(self.env_id, scale, 0), physical / scale

    def step(self, key: Key, rollout_state: None, states: Array, actions: Array):
        inner, scaled = self._inner(actions)
        return inner.step(key, None, states, scaled)

    def simulate(self, keys: Array, rollout_state: None, states: Array, actions: Array):
        """The whole horizon in one host call (``MujocoModel.simulate``)."""
        inner, scaled = self._inner(actions)
        return inner.simulate(keys, None, states, scaled)


def reset_seed(key: Key) -> int:
    """The integer seed given to ``env.reset(seed=...)`` for an episode's ``key``."""
    return int(np.asarray(jax.random.randint(key, (), 0, 2**31 - 1)))


class GymEnv:
    """A gymnasium env as a host environment (``reset``/``step`` on NumPy states).

    ``step`` records the last step's ``reward`` (the env's, or None when the task
    has its own ``cost_fn``), ``terminated``, ``truncated`` and ``done``; the host
    runner (:func:`vimpc.control.run_host_episode`) ends the episode at ``done``.

    Args:
        task: the :class:`GymTask`.
    """

    def __init__(self, task: GymTask):
        self.task = task
        self.env = _make(task.env_id, max_episode_steps=task.episode_length)
        space = self.env.action_space
        self._low = np.asarray(space.low, np.float64)
        self._high = np.asarray(space.high, np.float64)
        self._dtype = space.dtype
        self.reward: float | None = None
        self.terminated = False
        self.truncated = False
        self.done = False

    def _state(self, obs: np.ndarray) -> np.ndarray:
        if self.task.state == "obs":
            return np.asarray(obs, np.float32)
        data = self.env.unwrapped.data
        return np.concatenate([data.qpos, data.qvel]).astype(np.float32)

    def physical_action(self, action: np.ndarray) -> np.ndarray:
        """The env's action of a normalised ``action[nu]`` (clipped to [-1, 1])."""
        fraction = 0.5 * (np.clip(np.asarray(action, np.float64), -1.0, 1.0) + 1.0)
        return (self._low * (1.0 - fraction) + self._high * fraction).astype(
            self._dtype
        )

    def reset(self, key: Key) -> np.ndarray:
        """``env.reset(seed=reset_seed(key))``; the state."""
        obs, _ = self.env.reset(seed=reset_seed(key))
        self.reward, self.terminated, self.truncated, self.done = (
            None,
            False,
            False,
            False,
        )
        return self._state(obs)

    def step(self, key: Key, action: np.ndarray) -> np.ndarray:
        """One env step under the normalised ``action[nu]``; the next state."""
        del key
        obs, reward, terminated, truncated, _ = self.env.step(
            self.physical_action(action)
        )
        self.reward = float(reward) if self.task.uses_env_reward else None
        self.terminated, self.truncated = bool(terminated), bool(truncated)
        self.done = self.terminated or self.truncated
        return self._state(obs)

    def close(self) -> None:
        """Close the env."""
        self.env.close()


def make_gym_task(env_id: str, **overrides) -> GymTask:
    """The task of a gymnasium env id, fields overridden.

    Args:
        env_id: a registered gymnasium id.
        **overrides: :class:`GymTask` fields (``episode_length``, ``horizon``,
            ``state``, ``cost_fn``).

    Raises:
        ValueError: an unknown id (one line naming it), gymnasium or mujoco not
            installed (the line says what to install), no reward function.
        TypeError: an override that is not a field.
    """
    return GymTask(env_id=env_id, **overrides)


def run_settings(env_id: str, settings: dict[str, Any]) -> dict[str, Any]:
    """``vimpc run --env``'s settings: MuJoCo envs plan with their simulator.

    Args:
        env_id: the gymnasium id.
        settings: the user's ``--set`` values, which win.

    Returns:
        ``settings`` with ``task.state = "qpos_qvel"`` added for a MuJoCo env.
    """
    if env_id not in ENV_SPECS and "task.cost_fn" not in settings:
        return dict(settings)  # the task will refuse it (no reward function)
    default = {"task.state": "qpos_qvel"} if env_info(env_id).is_mujoco else {}
    return {**default, **settings}


__all__ = [
    "ENV_SPECS",
    "GYM_PREFIX",
    "EnvSpec",
    "GymEnv",
    "GymTask",
    "env_info",
    "inverted_pendulum_reward",
    "inverted_pendulum_terminal",
    "inverted_pendulum_termination",
    "make_gym_task",
    "pendulum_dynamics",
    "pendulum_reward",
    "reset_seed",
    "run_settings",
]
