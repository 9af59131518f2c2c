"""Soft Actor-Critic (SAC) with a state-value network: SMCP's proposal and value.

Haarnoja, Zhou, Abbeel & Levine, *Soft Actor-Critic: Off-Policy Maximum Entropy Deep
Reinforcement Learning with a Stochastic Actor*, ICML 2018,
https://arxiv.org/abs/1801.01290, sec. 4.2 and alg. 1, as used by Piché et al. 2019
(https://arxiv.org/abs/1811.00353, app. A.5): a Gaussian policy squashed by ``tanh``,
twin soft Q functions, a state-value network ``V_psi`` and its Polyak-averaged target
``V_psibar`` (the first SAC, which app. A.5 describes: "the value function, the
policy and the soft Q functions"), each a 2 x 256 ReLU MLP trained with Adam at
1e-3. With ``b`` the entropy weight (alpha of the SAC papers) and ``c`` the reward
scale, on a batch of transitions ``(s, a, r, s', d)``:

    y_Q = c r + discount (1 - d) V_psibar(s')                       (eq. 7-8)
    y_V = min_i Q_i(s, a~) - b log pi(a~ | s),  a~ ~ pi(. | s)        (eq. 5)
    J_pi = E[b log pi(a~ | s) - min_i Q_i(s, a~)]                     (eq. 12)

each Q regressed on ``y_Q`` and ``V`` on ``y_V`` (halved squared errors), the
policy loss through the reparameterised sample, and the target moved by
``V_psibar <- target_smoothing V_psibar + (1 - target_smoothing) V_psi``. The
entropy weight is fixed (the paper's reward scaling, ``b = 1``) or learned against
a target entropy, ``J(log b) = -log b E[log pi + target_entropy]`` (Haarnoja et al.
2018b, https://arxiv.org/abs/1812.05905, sec. 5). The two taking the minimum of the
twin Q functions for both the value target and the policy loss follows rlkit's SAC
(Pong 2018), which app. A.5 names.

The soft value learned here is that of the scaled reward ``c r`` with entropy
weight ``b``: ``V(s) / b`` is the log backward message of eq. (3.2) for the reward
``r / (b / c)``, which is how :mod:`vimpc.rl.smcp` uses it.

Updates are pure functions over immutable pytrees (:func:`update`,
:func:`update_many`); :func:`train` runs the host loop of ``vimpc train --planner
sac``: ``random_steps`` uniformly random transitions, then episodes of the
stochastic policy, after each of which SAC takes as many gradient steps as the
episode had environment steps (rlkit's batch schedule), and one deterministic
evaluation episode. Episodes run through :func:`vimpc.control.run_host_episode`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from vimpc.control import Controller, ControllerState, run_host_episode
from vimpc.io import parse_assignment, write_json, write_json_lines
from vimpc.planners.proposals import tanh_gaussian_sample
from vimpc.rl import checkpoint as ckpt
from vimpc.rl.buffer import ReplayBuffer
from vimpc.rl.host import make_env
from vimpc.types import Array, Key

METRICS_FILE = "metrics.jsonl"
CONFIG_FILE = "config.json"
#: Metric fields that measure wall time.
TIMING_FIELDS = ("time_s", "update_s", "ms_per_step_median")


@dataclasses.dataclass(frozen=True)
class SACConfig:
    """Settings of the SAC learner (app. A.5 of Piché et al. 2019).

    Attributes:
        hidden_width: units per hidden layer of every network (256).
        hidden_layers: hidden layers of every network (2).
        learning_rate: Adam's step size for all networks (1e-3).
        discount: gamma of the soft Bellman target.
        target_smoothing: share of the old target value network kept per update
            (1 - Polyak tau; 0.995 is tau = 0.005).
        batch_size: transitions per gradient step.
        reward_scale: c, multiplies the reward in the Q target (5: the scale
            Haarnoja et al. 2018 suggest for most MuJoCo tasks, which app. A.5 uses;
            with ``entropy_weight = 1`` the same policy as ``b = 0.2`` unscaled).
        entropy_weight: b > 0, the weight of ``-log pi`` (alpha of the SAC papers);
            the initial value when it is learned.
        learn_entropy_weight: learn ``log b`` against ``target_entropy``.
        target_entropy: the entropy the learned weight aims at (None: ``-nu``).
        log_std_min: lower clip of the policy's log standard deviation.
        log_std_max: upper clip of the policy's log standard deviation.
        updates_per_step: gradient steps per environment step.
    """

    hidden_width: int = 256
    hidden_layers: int = 2
    learning_rate: float = 1e-3
    discount: float = 0.99
    target_smoothing: float = 0.995
    batch_size: int = 256
    reward_scale: float = 5.0
    entropy_weight: float = 1.0
    learn_entropy_weight: bool = False
    target_entropy: float | None = None
    log_std_min: float = -20.0
    log_std_max: float = 2.0
    updates_per_step: int = 1

    def __post_init__(self):
        for name in ("hidden_width", "hidden_layers", "batch_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"sac.{name} must be an int >= 1, got {value!r}")
        if not self.learning_rate > 0:
            raise ValueError(f"sac.learning_rate must be > 0, got {self.learning_rate}")
        if not 0.0 <= self.discount <= 1.0:
            raise ValueError(f"sac.discount must be in [0, 1], got {self.discount}")
        if not 0.0 <= self.target_smoothing < 1.0:
            raise ValueError(
                f"sac.target_smoothing must be in [0, 1), got {self.target_smoothing}"
            )
        if not self.reward_scale > 0:
            raise ValueError(f"sac.reward_scale must be > 0, got {self.reward_scale}")
        if not self.entropy_weight > 0:
            raise ValueError(
                f"sac.entropy_weight must be > 0, got {self.entropy_weight}"
            )
        if not self.log_std_min < self.log_std_max:
            raise ValueError(
                f"sac.log_std_min ({self.log_std_min}) must be < log_std_max "
                f"({self.log_std_max})"
            )
        if self.updates_per_step < 0:
            raise ValueError(
                f"sac.updates_per_step must be >= 0, got {self.updates_per_step}"
            )


def _mlp(in_size: int, out_size: int, config: SACConfig, key: Key) -> eqx.nn.MLP:
    return eqx.nn.MLP(
        in_size,
        out_size,
        config.hidden_width,
        config.hidden_layers,
        activation=jax.nn.relu,
        key=key,
    )


class TanhGaussianPolicy(eqx.Module):
    """``pi(a | s)``: ``a = tanh(u)``, ``u ~ N(mu(s), diag(sigma(s)^2))``.

    Attributes:
        mlp: ``[nx] -> [2 nu]``, the mean and log standard deviation of ``u``.
        log_std_min: static lower clip of the log standard deviation.
        log_std_max: static upper clip.
    """

    mlp: eqx.nn.MLP
    log_std_min: float = eqx.field(static=True)
    log_std_max: float = eqx.field(static=True)

    def __call__(self, state: Array) -> tuple[Array, Array]:
        """``(mean[nu], log_std[nu])`` of the pre-squash Gaussian at ``state[nx]``."""
        mean, log_std = jnp.split(self.mlp(state), 2)
        return mean, jnp.clip(log_std, self.log_std_min, self.log_std_max)


class SoftQ(eqx.Module):
    """A soft Q function ``Q(s, a)``.

    Attributes:
        mlp: ``[nx + nu] -> [1]``.
    """

    mlp: eqx.nn.MLP

    def __call__(self, state: Array, action: Array) -> Array:
        """``Q`` of one ``state[nx]`` and ``action[nu]``, a scalar."""
        return self.mlp(jnp.concatenate([state, action]))[0]


class SoftValue(eqx.Module):
    """A soft state value ``V(s)``.

    Attributes:
        mlp: ``[nx] -> [1]``.
    """

    mlp: eqx.nn.MLP

    def __call__(self, state: Array) -> Array:
        """``V`` of one ``state[nx]``, a scalar."""
        return self.mlp(state)[0]


class SACNetworks(eqx.Module):
    """The trained parameters of SAC (one Adam state covers all of them).

    Attributes:
        policy: the squashed Gaussian policy.
        q: the twin soft Q functions, leaves stacked over ``[2, ...]``.
        value: ``V_psi``.
        log_entropy_weight: ``[]`` float32, ``log b``.
    """

    policy: TanhGaussianPolicy
    q: SoftQ
    value: SoftValue
    log_entropy_weight: Array

    def q_values(self, states: Array, actions: Array) -> Array:
        """Both Q functions on a batch: ``[2, B]`` of ``states[B, nx], actions[B, nu]``."""
        return eqx.filter_vmap(lambda q: jax.vmap(q)(states, actions))(self.q)

    def entropy_weight(self) -> Array:
        """``b = exp(log b)``, a scalar."""
        return jnp.exp(self.log_entropy_weight)


class SACState(NamedTuple):
    """The learner's state (no key, no configuration).

    Attributes:
        networks: the trained networks.
        target_value: ``V_psibar``, the Polyak average of ``networks.value``.
        opt_state: Adam's state over ``networks``.
        step: ``[]`` int32, gradient steps taken.
    """

    networks: SACNetworks
    target_value: SoftValue
    opt_state: Any
    step: Array


class Batch(NamedTuple):
    """Transitions ``(s, a, r, s', d)`` (leading axis: transition).

    Attributes:
        states: ``[B, nx]``.
        actions: ``[B, nu]`` normalised to ``[-1, 1]``.
        rewards: ``[B]`` the environment's rewards (unscaled).
        next_states: ``[B, nx]``.
        terminals: ``[B]`` float, 1 where the episode terminated (no bootstrap;
            a time-limit truncation is not a terminal).
    """

    states: Array
    actions: Array
    rewards: Array
    next_states: Array
    terminals: Array


def _optimizer(config: SACConfig) -> optax.GradientTransformation:
    return optax.adam(config.learning_rate)


def init(key: Key, *, state_dim: int, action_dim: int, config: SACConfig) -> SACState:
    """Fresh networks (equinox's default initialisation) and Adam state.

    Args:
        key: initialisation randomness.
        state_dim: nx.
        action_dim: nu.
        config: the learner's settings.

    Returns:
        The learner's state; the target value network starts equal to ``V_psi``.
    """
    if state_dim < 1 or action_dim < 1:
        raise ValueError(
            f"state_dim and action_dim must be >= 1, got {state_dim}, {action_dim}"
        )
    key_pi, key_q, key_v = jax.random.split(key, 3)
    policy = TanhGaussianPolicy(
        _mlp(state_dim, 2 * action_dim, config, key_pi),
        config.log_std_min,
        config.log_std_max,
    )
    q = eqx.filter_vmap(lambda k: SoftQ(_mlp(state_dim + action_dim, 1, config, k)))(
        jax.random.split(key_q, 2)
    )
    value = SoftValue(_mlp(state_dim, 1, config, key_v))
    networks = SACNetworks(
        policy,
        q,
        value,
        jnp.asarray(math.log(config.entropy_weight), jnp.float32),
    )
    opt_state = _optimizer(config).init(eqx.filter(networks, eqx.is_inexact_array))
    return SACState(networks, value, opt_state, jnp.zeros((), jnp.int32))


def q_target(
    target_value: SoftValue, batch: Batch, *, reward_scale: float, discount: float
) -> Array:
    """The soft Bellman target of the Q functions, ``[B]`` (eq. 7-8).

    ``y = reward_scale * r + discount * (1 - d) * V_psibar(s')``.
    """
    next_v = jax.vmap(target_value)(batch.next_states)
    return reward_scale * batch.rewards + discount * (1.0 - batch.terminals) * next_v


def value_target(key: Key, networks: SACNetworks, states: Array) -> tuple[Array, Array]:
    """The target of ``V_psi``, ``min_i Q_i(s, a~) - b log pi(a~ | s)`` (eq. 5).

    One reparameterised action ``a~ ~ pi(. | s)`` per state (the one-sample estimate
    of the expectation that SAC uses).

    Args:
        key: randomness of ``a~``.
        networks: the current networks.
        states: ``[B, nx]``.

    Returns:
        ``(target[B], log_prob[B])``, the log-density of the drawn actions.
    """
    mean, log_std = jax.vmap(networks.policy)(states)
    actions, log_prob, _ = tanh_gaussian_sample(key, mean, log_std)
    q_min = jnp.min(networks.q_values(states, actions), axis=0)
    return q_min - networks.entropy_weight() * log_prob, log_prob


def _stop_gradient(tree: Any) -> Any:
    # The MLPs hold their activation functions, which are not arrays.
    return jax.tree.map(
        lambda x: jax.lax.stop_gradient(x) if eqx.is_array(x) else x, tree
    )


def losses(
    networks: SACNetworks,
    target_value: SoftValue,
    key: Key,
    batch: Batch,
    config: SACConfig,
) -> tuple[Array, dict[str, Array]]:
    """The sum of SAC's losses, with stop-gradients so each trains its own network.

    Args:
        networks: the trained networks (differentiated).
        target_value: ``V_psibar`` (not differentiated).
        key: randomness of the policy's reparameterised actions.
        batch: the transitions.
        config: the learner's settings.

    Returns:
        ``(total, metrics)``; metrics are scalars (losses, entropy, weight, mean Q).
    """
    fixed = _stop_gradient(networks)
    y_q = jax.lax.stop_gradient(
        q_target(
            target_value,
            batch,
            reward_scale=config.reward_scale,
            discount=config.discount,
        )
    )
    q_pred = networks.q_values(batch.states, batch.actions)
    q_loss = 0.5 * jnp.mean(jnp.sum((q_pred - y_q[None]) ** 2, axis=0))

    # The policy's action, reparameterised: its gradient reaches the policy through
    # the frozen Q functions, and its log-density trains the entropy weight.
    mean, log_std = jax.vmap(networks.policy)(batch.states)
    actions, log_prob, _ = tanh_gaussian_sample(key, mean, log_std)
    q_new = jnp.min(fixed.q_values(batch.states, actions), axis=0)
    weight = fixed.entropy_weight()
    policy_loss = jnp.mean(weight * log_prob - q_new)

    y_v = jax.lax.stop_gradient(q_new - weight * log_prob)
    v_pred = jax.vmap(networks.value)(batch.states)
    v_loss = 0.5 * jnp.mean((v_pred - y_v) ** 2)

    total = q_loss + v_loss + policy_loss
    if config.learn_entropy_weight:
        target_entropy = (
            -float(actions.shape[-1])
            if config.target_entropy is None
            else config.target_entropy
        )
        entropy_gap = jax.lax.stop_gradient(log_prob + target_entropy)
        total = total - networks.log_entropy_weight * jnp.mean(entropy_gap)
    metrics = {
        "q_loss": q_loss,
        "v_loss": v_loss,
        "policy_loss": policy_loss,
        "entropy": -jnp.mean(log_prob),
        "entropy_weight": weight,
        "q_mean": jnp.mean(q_pred),
    }
    return total, metrics


def update(
    key: Key, state: SACState, batch: Batch, config: SACConfig
) -> tuple[SACState, dict[str, Array]]:
    """One gradient step of all networks on ``batch`` and one target update.

    Returns:
        ``(state, metrics)``.
    """
    grad_fn = eqx.filter_grad(losses, has_aux=True)
    grads, metrics = grad_fn(state.networks, state.target_value, key, batch, config)
    params = eqx.filter(state.networks, eqx.is_inexact_array)
    # optax's bias correction mixes a Python float with an int32 count, which the
    # strict promotion mode of the test suite rejects; the result is float32 anyway.
    with jax.numpy_dtype_promotion("standard"):
        updates, opt_state = _optimizer(config).update(grads, state.opt_state, params)
    networks = eqx.apply_updates(state.networks, updates)
    keep = config.target_smoothing
    target_value = jax.tree.map(
        lambda old, new: keep * old + (1.0 - keep) * new if eqx.is_array(old) else old,
        state.target_value,
        networks.value,
    )
    return SACState(networks, target_value, opt_state, state.step + 1), metrics


def sample_batch(key: Key, data: Batch, size: Array, batch_size: int) -> Batch:
    """``batch_size`` transitions drawn uniformly, with replacement.

    Only the first ``size`` rows of ``data`` (a fixed-capacity device buffer) hold
    transitions; the rest is padding and is never drawn.
    """
    index = jax.random.randint(key, (batch_size,), 0, jnp.maximum(size, 1))
    return jax.tree.map(lambda x: x[index], data)


def update_many(
    key: Key,
    state: SACState,
    data: Batch,
    size: Array,
    *,
    config: SACConfig,
    num_updates: int,
) -> tuple[SACState, dict[str, Array]]:
    """``num_updates`` gradient steps in one ``lax.scan``, each on a fresh batch.

    Args:
        key: randomness of the batches and of the policy's actions.
        state: the learner's state.
        data: the replay buffer on the device, ``[capacity, ...]`` per field.
        size: ``[]`` int32, how many rows of ``data`` hold transitions.
        config: the learner's settings.
        num_updates: static, >= 1.

    Returns:
        ``(state, metrics)`` with the metrics averaged over the steps.
    """
    # The MLPs hold their activation functions: only the arrays are scanned.
    arrays, static = eqx.partition(state, eqx.is_array)

    def body(carry, key_t):
        key_batch, key_loss = jax.random.split(key_t)
        batch = sample_batch(key_batch, data, size, config.batch_size)
        new, metrics = update(key_loss, eqx.combine(carry, static), batch, config)
        return eqx.filter(new, eqx.is_array), metrics

    arrays, metrics = jax.lax.scan(body, arrays, jax.random.split(key, num_updates))
    return eqx.combine(arrays, static), jax.tree.map(jnp.mean, metrics)


def policy_action(
    key: Key, policy: TanhGaussianPolicy, state: Array, *, deterministic: bool
) -> Array:
    """One action ``[nu]`` of the policy at ``state[nx]``: a draw, or ``tanh(mean)``."""
    mean, log_std = policy(state)
    if deterministic:
        return jnp.tanh(mean)
    return tanh_gaussian_sample(key, mean, log_std)[0]


class PolicyInfo(NamedTuple):
    """What the episode runner reads of a policy step.

    Attributes:
        num_finite: ``[]`` int32, 1 if the action is finite, else 0.
    """

    num_finite: Array


def policy_controller(task: Any, *, deterministic: bool = False) -> Controller:
    """A :class:`~vimpc.control.Controller` that acts with a SAC policy.

    ``act(key, state, observation, model)`` takes the policy as ``model``, so that
    new parameters do not retrace a jitted ``act``. It plans nothing
    (``planner=None``).

    Args:
        task: the task (its ``action_dim``).
        deterministic: act with ``tanh(mean)`` (evaluation) instead of sampling.

    Returns:
        The controller.
    """

    def init_fn(key: Key) -> ControllerState:
        del key
        return ControllerState(None, jnp.zeros((), jnp.int32))

    def act(key: Key, state: ControllerState, observation: Array, model=None):
        if model is None:
            raise ValueError("the SAC controller needs the policy as its model")
        action = policy_action(
            key, model, observation.astype(jnp.float32), deterministic=deterministic
        )
        finite = jnp.all(jnp.isfinite(action)).astype(jnp.int32)
        return action, ControllerState(None, state.step + 1), PolicyInfo(finite)

    return Controller(init=init_fn, act=act, planner=None, task=task)


class TransitionBuffer(NamedTuple):
    """Every transition with its reward and terminal flag (host NumPy).

    The ``(s, a, s')`` part is the MBRL loop's :class:`~vimpc.rl.buffer.ReplayBuffer`
    (what a dynamics model is fitted on); SAC also needs ``r`` and ``d``.

    Attributes:
        transitions: ``(s, a, s')``.
        rewards: ``[B]`` float32.
        terminals: ``[B]`` float32, 1 where the episode terminated.
    """

    transitions: ReplayBuffer
    rewards: np.ndarray
    terminals: np.ndarray

    @staticmethod
    def empty(state_dim: int, action_dim: int) -> TransitionBuffer:
        """A buffer with no transitions."""
        return TransitionBuffer(
            ReplayBuffer.empty(state_dim, action_dim),
            np.zeros((0,), np.float32),
            np.zeros((0,), np.float32),
        )

    @property
    def size(self) -> int:
        """Number of transitions."""
        return self.transitions.size

    def add_episode(
        self,
        states: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        terminated: bool,
    ) -> TransitionBuffer:
        """Append one episode ``states[T + 1], actions[T], rewards[T]``.

        Only the last transition can be terminal, and only when the environment
        ``terminated`` (a truncation bootstraps).
        """
        num = int(np.shape(actions)[0])
        if np.shape(rewards) != (num,):
            raise ValueError(
                f"rewards must have shape [{num}], got {np.shape(rewards)}"
            )
        terminals = np.zeros((num,), np.float32)
        if terminated and num:
            terminals[-1] = 1.0
        return TransitionBuffer(
            self.transitions.add(states[:-1], actions, states[1:]),
            np.concatenate([self.rewards, np.asarray(rewards, np.float32)]),
            np.concatenate([self.terminals, terminals]),
        )

    def device_batch(self, capacity: int) -> tuple[Batch, Array]:
        """The last ``capacity`` transitions, zero-padded to ``capacity`` rows.

        A fixed shape, so that a jitted :func:`update_many` never retraces as the
        buffer grows.

        Returns:
            ``(data, size)``: the padded :class:`Batch` and ``[]`` int32 rows filled.
        """
        size = min(self.size, capacity)
        start = self.size - size

        def pad(x: np.ndarray) -> Array:
            out = np.zeros((capacity,) + x.shape[1:], np.float32)
            out[:size] = x[start:]
            return jnp.asarray(out)

        tr = self.transitions
        data = Batch(
            pad(tr.states),
            pad(tr.actions),
            pad(self.rewards),
            pad(tr.next_states),
            pad(self.terminals),
        )
        return data, jnp.asarray(size, jnp.int32)

    def as_dict(self) -> dict[str, np.ndarray]:
        """Flat arrays (what a checkpoint stores)."""
        return {
            **self.transitions._asdict(),
            "rewards": self.rewards,
            "terminals": self.terminals,
        }

    @staticmethod
    def from_dict(data: Mapping[str, np.ndarray]) -> TransitionBuffer:
        """Inverse of :meth:`as_dict`."""
        return TransitionBuffer(
            ReplayBuffer(
                np.asarray(data["states"], np.float32),
                np.asarray(data["actions"], np.float32),
                np.asarray(data["next_states"], np.float32),
            ),
            np.asarray(data["rewards"], np.float32),
            np.asarray(data["terminals"], np.float32),
        )


class Updater:
    """Jitted SAC updates in chunks of fixed length (one compile per chunk size).

    ``run(key, state, buffer, num)`` takes ``num`` gradient steps: ``num //
    chunk`` scans of ``chunk`` steps and then single steps, so that episodes of any
    length reuse two compiled functions.

    Args:
        config: the learner's settings.
        capacity: rows of the device buffer.
        chunk: gradient steps per compiled scan.
    """

    def __init__(self, config: SACConfig, capacity: int, chunk: int = 50):
        self.config = config
        self.capacity = int(capacity)
        self.chunk = int(chunk)
        self._many = {
            n: eqx.filter_jit(
                lambda k, s, d, z, n=n: update_many(
                    k, s, d, z, config=config, num_updates=n
                )
            )
            for n in {1, self.chunk}
        }

    def run(
        self, key: Key, state: SACState, buffer: TransitionBuffer, num: int
    ) -> tuple[SACState, dict[str, float]]:
        """``num`` gradient steps on ``buffer``; metrics averaged over the calls."""
        if num <= 0:
            return state, {}
        data, size = buffer.device_batch(self.capacity)
        sums: dict[str, float] = {}
        calls = 0
        plan = [self.chunk] * (num // self.chunk) + [1] * (num % self.chunk)
        for n, key_n in zip(plan, jax.random.split(key, len(plan)), strict=True):
            state, metrics = self._many[n](key_n, state, data, size)
            weight = n / num
            for name, value in metrics.items():
                sums[name] = sums.get(name, 0.0) + weight * float(value)
            calls += 1
        return state, sums


# -- the model-free loop of `vimpc train --planner sac` ---------------------------


@dataclasses.dataclass(frozen=True)
class SACLoopConfig:
    """Settings of one SAC run.

    Attributes:
        task: a task name, ``MODULE:NAME``, or ``gym:ID`` (a gymnasium env).
        planner: always ``"sac"`` (the run directory's planner field).
        total_steps: environment steps of the run (random ones included).
        episodes: stop after this many policy episodes (None: only ``total_steps``).
        random_steps: uniformly random transitions first (app. A.5: 1000).
        eval_episodes: deterministic evaluation episodes after each policy episode.
        sac: the learner's settings.
        task_overrides: ``((name, value), ...)`` task fields.
    """

    task: str = "gym:Pendulum-v1"
    planner: str = "sac"
    total_steps: int = 15000
    episodes: int | None = None
    random_steps: int = 1000
    eval_episodes: int = 1
    sac: SACConfig = SACConfig()
    task_overrides: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self):
        if self.planner != "sac":
            raise ValueError(
                f"SACLoopConfig.planner must be 'sac', got {self.planner!r}"
            )
        if self.total_steps < 1:
            raise ValueError(f"total_steps must be >= 1, got {self.total_steps}")
        if self.episodes is not None and self.episodes < 0:
            raise ValueError(f"episodes must be >= 0, got {self.episodes}")
        if self.random_steps < 0:
            raise ValueError(f"random_steps must be >= 0, got {self.random_steps}")
        if self.eval_episodes < 0:
            raise ValueError(f"eval_episodes must be >= 0, got {self.eval_episodes}")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        out = dataclasses.asdict(self)
        out["task_overrides"] = dict(self.task_overrides)
        return out

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> SACLoopConfig:
        """Inverse of :meth:`to_dict`."""
        data = dict(data)
        sac = SACConfig(**dict(data.pop("sac", {})))
        overrides = tuple(sorted(dict(data.pop("task_overrides", {})).items()))
        return SACLoopConfig(sac=sac, task_overrides=overrides, **data)


def apply_sac_overrides(
    config: SACLoopConfig, settings: Iterable[str]
) -> SACLoopConfig:
    """Apply ``key=value`` strings: loop fields, ``sac.<field>``, ``task.<field>``.

    Raises:
        ValueError: a malformed setting or an unknown key (the message names it).
    """
    loop_fields = {f.name for f in dataclasses.fields(SACLoopConfig)} - {
        "sac",
        "task_overrides",
        "planner",
    }
    sac_fields = {f.name for f in dataclasses.fields(SACConfig)}
    updates: dict[str, Any] = {}
    sac_updates: dict[str, Any] = {}
    task = dict(config.task_overrides)
    for setting in settings:
        name, value = parse_assignment(setting)
        if name.startswith("sac."):
            field = name[len("sac.") :]
            if field not in sac_fields:
                raise ValueError(
                    f"unknown setting {name!r}; sac settings: "
                    f"{', '.join(sorted(sac_fields))}"
                )
            sac_updates[field] = value
        elif name.startswith("task."):
            task[name[len("task.") :]] = value
        elif name in loop_fields:
            updates[name] = value
        else:
            raise ValueError(
                f"unknown setting {name!r} for --planner sac; valid: "
                f"{', '.join(sorted(loop_fields))}, sac.<field>, task.<field>"
            )
    return dataclasses.replace(
        config,
        **updates,
        sac=dataclasses.replace(config.sac, **sac_updates),
        task_overrides=tuple(sorted(task.items())),
    )


def make_rl_task(name: str, overrides: Mapping[str, Any] = ()) -> Any:
    """The task of a model-free run: ``gym:ID`` keeps the env's own reward.

    A gymnasium id needs no JAX reward function here (SAC learns from the env's
    reward), so it becomes a :class:`~vimpc.tasks.gym_rl.GymRewardTask`; anything
    else goes through :func:`vimpc.tasks.make_task`.

    Raises:
        ValueError: an unknown task or env id, an env without a bounded 1-D ``Box``
            action space, bad overrides.
        KeyError: an unknown registered task name.
    """
    from vimpc.tasks import make_task
    from vimpc.tasks.gym_env import GYM_PREFIX
    from vimpc.tasks.gym_rl import GymRewardTask

    overrides = dict(overrides)
    try:
        if name.startswith(GYM_PREFIX):
            return GymRewardTask(env_id=name[len(GYM_PREFIX) :], **overrides)
        return make_task(name, **overrides)
    except TypeError as err:
        raise ValueError(f"bad task setting for {name!r}: {err}") from None


class SACLoopState(NamedTuple):
    """State of a SAC run after some episodes.

    Attributes:
        episode: episodes completed (random ones included).
        steps: environment steps taken.
        pending: steps whose gradient updates are still to be taken.
        key: the loop's key, split once per episode.
        learner: the SAC state.
        buffer: every transition so far.
        metrics: one dict per completed episode.
    """

    episode: int
    steps: int
    pending: int
    key: Key
    learner: SACState
    buffer: TransitionBuffer
    metrics: list[dict[str, Any]]


def _learner_arrays(learner: SACState) -> Any:
    # The MLPs hold their activation functions: a checkpoint stores the arrays only.
    return eqx.filter(
        (learner.networks, learner.target_value, learner.step), eqx.is_array
    )


def _save(out: Path, state: SACLoopState, config: SACLoopConfig) -> None:
    learner = state.learner
    ckpt.save(
        out,
        {
            "config": config.to_dict(),
            "episode": state.episode,
            "key": state.key,
            "model": _learner_arrays(learner),
            "opt_state": learner.opt_state,
            "buffer": {
                **state.buffer.as_dict(),
                "steps": np.asarray(state.steps),
                "pending": np.asarray(state.pending),
            },
            "metrics": state.metrics,
        },
    )
    write_json_lines(out / METRICS_FILE, state.metrics)


def _load(out: Path, config: SACLoopConfig, template: SACState) -> SACLoopState:
    episode, key, arrays, opt_state, buffer, metrics = ckpt.load(
        out, config.to_dict(), _learner_arrays(template), template.opt_state
    )
    static = eqx.filter(
        (template.networks, template.target_value, template.step),
        eqx.is_array,
        inverse=True,
    )
    networks, target_value, step = eqx.combine(arrays, static)
    return SACLoopState(
        int(episode),
        int(buffer["steps"]),
        int(buffer["pending"]),
        key,
        SACState(networks, target_value, opt_state, step),
        TransitionBuffer.from_dict(buffer),
        list(metrics),
    )


def train(
    key: Key,
    config: SACLoopConfig,
    *,
    out_dir: str | Path | None = None,
    resume: bool = False,
    progress_fn: Callable[[dict[str, Any]], None] | None = None,
    extra_config: dict[str, Any] | None = None,
) -> tuple[SACLoopState, list[dict[str, Any]]]:
    """Run (or resume) SAC on a task: random steps, then policy episodes.

    Args:
        key: the run's key (ignored when resuming).
        config: the run's settings.
        out_dir: where ``config.json``, the checkpoint and ``metrics.jsonl``
            go (None: nothing is written).
        resume: continue from ``out_dir``'s checkpoint.
        progress_fn: called with ``{"event": "step", ...}`` after every step and
            ``{"event": "episode", **row}`` after every episode.
        extra_config: fields stored beside the config in ``config.json``.

    Returns:
        ``(state, metrics)``: the final state and one row per episode (``kind``
        ``"random"`` or ``"sac"``, ``return``, ``eval_return``, losses, ...).
    """
    out = Path(out_dir) if out_dir is not None else None
    if resume and out is None:
        raise ValueError("resume needs out_dir")
    task = make_rl_task(config.task, dict(config.task_overrides))
    key_init, key_loop = jax.random.split(key)
    learner = init(
        key_init,
        state_dim=task.state_dim,
        action_dim=task.action_dim,
        config=config.sac,
    )
    if resume:
        state = _load(out, config, learner)
    else:
        state = SACLoopState(
            0,
            0,
            0,
            key_loop,
            learner,
            TransitionBuffer.empty(task.state_dim, task.action_dim),
            [],
        )
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_json(
            out / CONFIG_FILE, {"config": config.to_dict(), **(extra_config or {})}
        )
    env = make_env(task)
    explore = policy_controller(task)
    greedy = policy_controller(task, deterministic=True)
    explore_fn = eqx.filter_jit(explore.act)
    greedy_fn = eqx.filter_jit(greedy.act)
    updater = Updater(config.sac, capacity=config.total_steps)
    length = int(task.episode_length)
    policy_episodes = sum(1 for row in state.metrics if row.get("kind") == "sac")
    while state.steps < config.total_steps and (
        config.episodes is None or policy_episodes < config.episodes
    ):
        index = state.episode
        start = time.perf_counter()
        key_next, key_episode, key_update, key_eval = jax.random.split(state.key, 4)
        is_random = state.steps < config.random_steps
        budget = (
            config.random_steps if is_random else config.total_steps
        ) - state.steps
        steps = min(length, budget)

        def step_fn(t, _, index=index, steps=steps):
            if progress_fn is not None:
                progress_fn(
                    {"event": "step", "episode": index, "t": t, "length": steps}
                )

        episode = run_host_episode(
            key_episode,
            task,
            env,
            length=steps,
            controller=None if is_random else explore,
            act_fn=None if is_random else explore_fn,
            model=None if is_random else state.learner.networks.policy,
            step_fn=step_fn,
        )
        taken = int(episode.actions.shape[0])
        buffer = state.buffer.add_episode(
            episode.states, episode.actions, episode.rewards, episode.terminated
        )
        row: dict[str, Any] = {
            "episode": index,
            "kind": "random" if is_random else "sac",
            "return": episode.total_return,
            "steps": taken,
            "total_steps": state.steps + taken,
        }
        if not is_random:
            row["ms_per_step_median"] = float(np.median(episode.ms_per_step))
        pending = state.pending + taken * config.sac.updates_per_step
        learner = state.learner
        if state.steps + taken >= config.random_steps and pending:
            update_start = time.perf_counter()
            learner, losses_row = updater.run(key_update, learner, buffer, pending)
            row.update(
                losses_row, updates=pending, update_s=time.perf_counter() - update_start
            )
            pending = 0
        if not is_random and config.eval_episodes:
            returns = [
                run_host_episode(
                    k,
                    task,
                    env,
                    length=length,
                    controller=greedy,
                    act_fn=greedy_fn,
                    model=learner.networks.policy,
                ).total_return
                for k in jax.random.split(key_eval, config.eval_episodes)
            ]
            row["eval_return"] = float(np.mean(returns))
        row["time_s"] = time.perf_counter() - start
        state = SACLoopState(
            index + 1,
            state.steps + taken,
            pending,
            key_next,
            learner,
            buffer,
            state.metrics + [row],
        )
        policy_episodes += 0 if is_random else 1
        if out is not None:
            _save(out, state, config)
        if progress_fn is not None:
            progress_fn({"event": "episode", **row})
    return state, state.metrics


__all__ = [
    "Batch",
    "PolicyInfo",
    "SACConfig",
    "SACLoopConfig",
    "SACLoopState",
    "SACNetworks",
    "SACState",
    "SoftQ",
    "SoftValue",
    "TanhGaussianPolicy",
    "TransitionBuffer",
    "Updater",
    "apply_sac_overrides",
    "init",
    "losses",
    "make_rl_task",
    "policy_action",
    "policy_controller",
    "q_target",
    "sample_batch",
    "train",
    "update",
    "update_many",
    "value_target",
]
