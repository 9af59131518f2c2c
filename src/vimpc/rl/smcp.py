"""SMCP with a learned model: SAC as proposal and value, fig. 4.2 of Piché et al.

Piché, Thomas, Ibrahim, Bengio & Pal, *Probabilistic Planning with Sequential Monte
Carlo Methods*, ICLR 2019, https://arxiv.org/abs/1811.00353, sec. 3.4, 4.2, alg. 1
and 2, app. A.5-A.8.

The planners (:func:`vimpc.planners.smc.smc_sir`, ``smc_sis``, and the baselines
``cem`` and ``random_shooting``) plan in a **learned model** (app. A.5):

* a probabilistic ensemble of the state change (:mod:`vimpc.models.ensemble`,
  PETS's networks, table A.3's 3 x 256 layers), trained for ``model_epochs = 10``
  epochs on every stored transition after each episode;
* a deterministic reward ``r = g(s, Delta s) - alpha ||a||^2`` (eq. A.4):
  :class:`RewardModel` learns ``g`` from the current state and the state change (a
  leaky-ReLU MLP, mean squared error, the same 10 epochs) and the action penalty
  ``alpha`` is the environment's own (:data:`ACTION_PENALTY`, in the env's action
  units).

For SIR and SIS the proposal is the SAC policy (:class:`TanhGaussianProposal`) and
the backward message is SAC's soft value. SAC's value is that of the scaled reward
``c r`` with entropy weight ``b`` (:mod:`vimpc.rl.sac`), so the value in eq. (3.3),
whose rewards are divided by the SMC temperature ``T``, is

    V(s) = V_psi(s) / (c T),

exact when ``T = b / c`` (the default ``temperature=None``: the weights are then
SAC's soft advantages, and SAC's policy is the optimal proposal of a perfect
model) and the reward-unit value divided by ``T`` otherwise (table A.3's
temperatures). The loop is alg. 1's: 1000 random transitions first (app. A.5), then
one MPC episode after another; after every episode the model and the reward are
refitted and SAC takes one gradient step per environment step (as in
:mod:`vimpc.rl.sac`). Episodes run through :func:`vimpc.control.run_host_episode`.

Logged per episode: the return, the held-out NLL of the model on the episode's
transitions before the refit (fig. A.2), the normalised ESS of app. A.8 averaged over
the episode's steps (fig. A.1) and the mean ESS per planning depth.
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
from vimpc.io import as_tuples, parse_assignment, write_json, write_json_lines
from vimpc.models.ensemble import ProbabilisticEnsemble, ensemble
from vimpc.models.normalizer import STD_FLOOR, Normalizer
from vimpc.models.train import TrainConfig, fit, init_optimizer
from vimpc.planners import build_planner
from vimpc.planners.proposals import FunctionValue, TanhGaussianProposal
from vimpc.planners.smc import SMCState, normalized_ess
from vimpc.rl import checkpoint as ckpt
from vimpc.rl import sac
from vimpc.rl.host import make_env
from vimpc.types import CONTROL_HIGH, CONTROL_LOW, Array, Key

METRICS_FILE = "metrics.jsonl"
CONFIG_FILE = "config.json"
#: Planners of the comparison of fig. 4.2 that plan in the learned model.
PLANNERS = ("smc_sir", "smc_sis", "cem", "random_shooting")
SMC_PLANNERS = ("smc_sir", "smc_sis")
#: The most particles any method uses (app. A.5).
MAX_PARTICLES = 2500

#: The action penalty ``alpha`` of eq. (A.4) per env id, the coefficient of the
#: squared action (in the env's units) in the env's reward, read from gymnasium's
#: sources (``ctrl_cost_weight``; Pendulum's ``0.001 u^2``). Ids not listed: 0 (the
#: whole reward is learned).
ACTION_PENALTY: dict[str, float] = {
    "Pendulum-v1": 0.001,
    "InvertedPendulum-v5": 0.0,
    "HalfCheetah-v5": 0.1,
    "HalfCheetah-v4": 0.1,
    "Hopper-v5": 1e-3,
    "Hopper-v4": 1e-3,
    "Walker2d-v5": 1e-3,
    "Walker2d-v4": 1e-3,
    "Ant-v5": 0.5,
    "Ant-v4": 0.5,
}


# -- the learned reward (eq. A.4) ---------------------------------------------------


class RewardModel(eqx.Module):
    """``r(s, a, s') = g(s, s' - s) - alpha ||a_env||^2`` (eq. A.4).

    Attributes:
        mlp: ``[2 nx] -> [1]`` on the normalised ``(s, s' - s)``, leaky ReLU.
        normalizer: input normaliser over ``2 nx`` features.
        output: the scale of ``g`` (the MLP predicts ``(g - mean) / std``).
        action_mid: ``[nu]`` centre of the env's action box.
        action_half: ``[nu]`` half-width of the env's action box.
        action_penalty: ``[]`` alpha, per squared env action unit.
    """

    mlp: eqx.nn.MLP
    normalizer: Normalizer
    output: Normalizer
    action_mid: Array
    action_half: Array
    action_penalty: Array

    def features(self, state: Array, next_state: Array) -> Array:
        """The normalised input ``[2 nx]`` of one transition."""
        return self.normalizer.normalize(jnp.concatenate([state, next_state - state]))

    def learned(self, state: Array, next_state: Array) -> Array:
        """``g(s, s' - s)``, a scalar."""
        out = self.mlp(self.features(state, next_state))
        return self.output.denormalize(out)[0]

    def penalty(self, action: Array) -> Array:
        """``alpha ||a_env||^2`` of a normalised ``action[nu]`` (clipped to the box)."""
        physical = self.action_mid + self.action_half * jnp.clip(
            action, CONTROL_LOW, CONTROL_HIGH
        )
        return self.action_penalty * jnp.sum(physical**2)

    def __call__(self, state: Array, action: Array, next_state: Array) -> Array:
        """The reward of one transition, a scalar."""
        return self.learned(state, next_state) - self.penalty(action)


def reward_model(
    *,
    key: Key,
    state_dim: int,
    action_low: Iterable[float],
    action_high: Iterable[float],
    action_penalty: float = 0.0,
    width: int = 256,
    depth: int = 3,
) -> RewardModel:
    """A freshly initialised :class:`RewardModel` (identity normalisers).

    Args:
        key: initialisation randomness.
        state_dim: nx.
        action_low: the env's action lower bounds ``[nu]``.
        action_high: the env's action upper bounds ``[nu]``.
        action_penalty: alpha of eq. (A.4), >= 0.
        width: hidden units per layer (table A.3: 256).
        depth: hidden layers (table A.3: 3).

    Returns:
        The model.
    """
    if action_penalty < 0:
        raise ValueError(f"action_penalty must be >= 0, got {action_penalty}")
    low = jnp.asarray(tuple(action_low), jnp.float32)
    high = jnp.asarray(tuple(action_high), jnp.float32)
    mlp = eqx.nn.MLP(
        2 * state_dim, 1, width, depth, activation=jax.nn.leaky_relu, key=key
    )
    return RewardModel(
        mlp,
        Normalizer.identity(2 * state_dim),
        Normalizer.identity(1),
        0.5 * (low + high),
        0.5 * (high - low),
        jnp.asarray(action_penalty, jnp.float32),
    )


def _reward_loss(model: RewardModel, x: Array, y: Array) -> Array:
    pred = jax.vmap(model.mlp)(x)[:, 0]
    return jnp.mean((pred - y) ** 2)


def _reward_steps(
    key: Key,
    model: RewardModel,
    opt_state: Any,
    x: Array,
    y: Array,
    size: Array,
    *,
    batch_size: int,
    learning_rate: float,
    num_steps: int,
) -> tuple[RewardModel, Any, Array]:
    optimizer = optax.adam(learning_rate)
    arrays, static = eqx.partition(model, eqx.is_array)

    def body(carry, key_t):
        params, opt = carry
        index = jax.random.randint(key_t, (batch_size,), 0, jnp.maximum(size, 1))
        current = eqx.combine(params, static)
        loss, grads = eqx.filter_value_and_grad(_reward_loss)(
            current, x[index], y[index]
        )
        # optax's bias correction mixes a Python float with an int32 count, which
        # the strict promotion mode of the test suite rejects.
        with jax.numpy_dtype_promotion("standard"):
            updates, opt = optimizer.update(
                grads, opt, eqx.filter(current, eqx.is_inexact_array)
            )
        new = eqx.apply_updates(current, updates)
        return (eqx.filter(new, eqx.is_array), opt), loss

    (arrays, opt_state), loss = jax.lax.scan(
        body, (arrays, opt_state), jax.random.split(key, num_steps)
    )
    return eqx.combine(arrays, static), opt_state, jnp.mean(loss)


class RewardTrainer:
    """Fits :class:`RewardModel` s on growing data with fixed-shape jitted scans.

    ``fit`` refits the normalisers on all data and takes ``epochs * B / batch``
    Adam steps on uniformly drawn batches (the expected number of passes of
    ``epochs`` epochs), in scans of ``chunk`` steps over a device copy zero-padded
    to ``capacity`` rows, so that a growing buffer compiles two functions once.

    Args:
        capacity: rows of the device copy (the run's total transitions).
        learning_rate: Adam's step size (app. A.5: 1e-3).
        batch_size: transitions per step.
        chunk: steps per compiled scan.
    """

    def __init__(
        self,
        capacity: int,
        *,
        learning_rate: float = 1e-3,
        batch_size: int = 256,
        chunk: int = 50,
    ):
        self.capacity = int(capacity)
        self.learning_rate = float(learning_rate)
        self.batch_size = int(batch_size)
        self.chunk = int(chunk)
        self._steps = {
            n: eqx.filter_jit(
                lambda k, m, o, x, y, z, n=n: _reward_steps(
                    k,
                    m,
                    o,
                    x,
                    y,
                    z,
                    batch_size=self.batch_size,
                    learning_rate=self.learning_rate,
                    num_steps=n,
                )
            )
            for n in {1, self.chunk}
        }

    def init(self, model: RewardModel) -> Any:
        """Adam's state over the MLP's parameters."""
        return optax.adam(self.learning_rate).init(
            eqx.filter(model, eqx.is_inexact_array)
        )

    def fit(
        self,
        key: Key,
        model: RewardModel,
        opt_state: Any,
        buffer: sac.TransitionBuffer,
        *,
        epochs: int,
    ) -> tuple[RewardModel, Any, float]:
        """Refit on every transition of ``buffer`` (the last ``capacity`` ones).

        Returns:
            ``(model, opt_state, mse)``, the last chunk's mean squared error in the
            standardised units of ``g``.
        """
        tr = buffer.transitions
        size = min(buffer.size, self.capacity)
        if size == 0:
            raise ValueError("cannot fit the reward: the replay buffer is empty")
        states = tr.states[-size:].astype(np.float64)
        deltas = tr.next_states[-size:].astype(np.float64) - states
        x = np.concatenate([states, deltas], axis=1)
        penalty = np.asarray(
            jax.vmap(model.penalty)(jnp.asarray(tr.actions[-size:])), np.float64
        )
        g = buffer.rewards[-size:].astype(np.float64) + penalty
        x_mean, x_std = x.mean(axis=0), x.std(axis=0)
        x_std = np.where(x_std < STD_FLOOR, 1.0, x_std)
        g_mean, g_std = g.mean(), g.std()
        g_std = 1.0 if g_std < STD_FLOOR else g_std
        model = eqx.tree_at(
            lambda m: (m.normalizer, m.output),
            model,
            (
                Normalizer(
                    jnp.asarray(x_mean, jnp.float32), jnp.asarray(x_std, jnp.float32)
                ),
                Normalizer(
                    jnp.asarray([g_mean], jnp.float32),
                    jnp.asarray([g_std], jnp.float32),
                ),
            ),
        )

        def pad(values: np.ndarray) -> Array:
            out = np.zeros((self.capacity,) + values.shape[1:], np.float32)
            out[:size] = values
            return jnp.asarray(out)

        x_dev = pad((x - x_mean) / x_std)
        y_dev = pad((g - g_mean) / g_std)
        num = max(1, math.ceil(epochs * size / self.batch_size))
        plan = [self.chunk] * (num // self.chunk) + [1] * (num % self.chunk)
        loss = float("nan")
        size_dev = jnp.asarray(size, jnp.int32)
        for n, key_n in zip(plan, jax.random.split(key, len(plan)), strict=True):
            model, opt_state, chunk_loss = self._steps[n](
                key_n, model, opt_state, x_dev, y_dev, size_dev
            )
            if n == self.chunk or loss != loss:
                loss = float(chunk_loss)
        return model, opt_state, loss


# -- the planning problem in the learned model --------------------------------------


class LearnedProblem(eqx.Module):
    """A planning problem in the learned ensemble with the learned reward.

    Offers both interfaces of DESIGN.md section 3: ``evaluate(key, controls[N, H,
    nu]) -> costs[N, P]`` for the sequence planners (CEM, random shooting) and
    ``init_step``/``step`` for SMC. Costs are ``-r`` of :class:`RewardModel`.

    Attributes:
        model: the ensemble of state changes.
        reward: the learned reward.
        state: ``[nx]`` the current state.
        rollouts_per_sample: static P, trajectory samples per sequence.
        action_dim: static nu.
    """

    model: ProbabilisticEnsemble
    reward: RewardModel
    state: Array
    rollouts_per_sample: int = eqx.field(static=True, default=1)
    action_dim: int = eqx.field(static=True, default=1)

    def _costs(self, states: Array, actions: Array, next_states: Array) -> Array:
        return -jax.vmap(self.reward)(states, actions, next_states)

    def init_step(self, key: Key, num_rows: int) -> Any:
        """The ensemble's per-row state (a TS-infinity member per row, or None)."""
        return self.model.init_step(key, num_rows)

    def step(
        self, key: Key, step_state: Any, states: Array, actions: Array
    ) -> tuple[Array, Array]:
        """``(next_states[N, nx], costs[N])`` of one batched transition."""
        actions = jnp.clip(actions, CONTROL_LOW, CONTROL_HIGH)
        next_states = self.model.step(key, step_state, states, actions)
        return next_states, self._costs(states, actions, next_states)

    def evaluate(self, key: Key, controls: Array) -> Array:
        """Costs ``[N, P]`` of ``controls[N, H, nu]`` (each rolled out P times)."""
        num, horizon, _ = controls.shape
        rows = num * self.rollouts_per_sample
        actions = jnp.repeat(
            jnp.clip(controls, CONTROL_LOW, CONTROL_HIGH), self.rollouts_per_sample, 0
        )
        key_init, key_steps = jax.random.split(key)
        rollout_state = self.model.init_rollout(key_init, rows)
        states0 = jnp.broadcast_to(self.state, (rows,) + self.state.shape)

        def body(states, inputs):
            key_t, action_t = inputs
            next_states = self.model.step(key_t, rollout_state, states, action_t)
            return next_states, self._costs(states, action_t, next_states)

        _, costs = jax.lax.scan(
            body,
            states0,
            (jax.random.split(key_steps, horizon), jnp.swapaxes(actions, 0, 1)),
        )
        return costs.sum(axis=0).reshape(num, self.rollouts_per_sample)


class ScaledValue(eqx.Module):
    """``V(s) * scale``: a learned value in the units of the SMC weights.

    Attributes:
        value: a module of one state, e.g. SAC's :class:`~vimpc.rl.sac.SoftValue`
            or a :class:`~vimpc.rl.value_iteration.CostToGo`.
        scale: ``[]`` float32, ``1 / (c T)`` for SAC's value, ``-1 / T`` for a
            cost-to-go.
    """

    value: Callable[[Array], Array]
    scale: Array

    def __call__(self, state: Array) -> Array:
        """The scaled value of one ``state[nx]``."""
        return self.value(state) * self.scale


class SMCPModel(eqx.Module):
    """What an SMCP step plans with: the learned model and, for SMC, SAC.

    Attributes:
        dynamics: the ensemble.
        reward: the learned reward.
        policy: SAC's policy (the proposal), or None for CEM / random shooting.
        value: SAC's value network, or None.
        value_scale: ``[]`` float32, ``1 / (c T)``.
    """

    dynamics: ProbabilisticEnsemble
    reward: RewardModel
    policy: sac.TanhGaussianPolicy | None
    value: sac.SoftValue | None
    value_scale: Array


def smcp_controller(
    planner: Any, task: Any, *, rollouts_per_sample: int = 1
) -> Controller:
    """A receding-horizon controller that plans in an :class:`SMCPModel`.

    ``act(key, state, observation, model)`` puts the model's SAC policy and scaled
    value into an SMC planner's state (they are leaves, so new parameters do not
    retrace), plans, executes the first action and shifts by one step.

    Args:
        planner: an SMC, CEM or random-shooting planner.
        task: the task (its ``action_dim``).
        rollouts_per_sample: P for the sequence planners.

    Returns:
        The controller.
    """

    def init_fn(key: Key) -> ControllerState:
        return ControllerState(planner.init(key), jnp.zeros((), jnp.int32))

    def act(key: Key, state: ControllerState, observation: Array, model: SMCPModel):
        planner_state = state.planner
        if isinstance(planner_state, SMCState) and model.policy is not None:
            planner_state = planner_state._replace(
                proposal=TanhGaussianProposal(model.policy),
                value=FunctionValue(ScaledValue(model.value, model.value_scale)),
            )
        problem = LearnedProblem(
            model.dynamics,
            model.reward,
            observation.astype(jnp.float32),
            rollouts_per_sample,
            task.action_dim,
        )
        controls, planner_state, info = planner.plan(key, planner_state, problem)
        planner_state = planner.shift(planner_state, 1)
        return controls[0], ControllerState(planner_state, state.step + 1), info

    return Controller(init=init_fn, act=act, planner=planner, task=task)


# -- the loop -----------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SMCPConfig:
    """Settings of one run of the fig. 4.2 comparison.

    Attributes:
        task: ``gym:ID`` (an env, its own reward) or a task name.
        planner: one of :data:`PLANNERS`.
        total_steps: environment steps of the run (random ones included).
        random_steps: uniformly random transitions first (app. A.5: 1000).
        num_samples: N, particles or sequences per step (at most 2500, app. A.5).
        horizon: H.
        temperature: T of eq. (3.3) for SMC; None: SAC's ``b / c``.
        rollouts_per_sample: P, trajectory samples per sequence (CEM, RS).
        num_members: E, ensemble members.
        hidden: hidden widths of every member (table A.3: 3 x 256).
        propagation: ``"ts1"``, ``"tsinf"`` or ``"expectation"``.
        model_epochs: epochs of every refit of the model and the reward (10).
        reward_width: hidden units of the reward MLP.
        reward_depth: hidden layers of the reward MLP.
        action_penalty: alpha of eq. (A.4); None: :data:`ACTION_PENALTY` (else 0).
        train: the ensemble's training settings (``max_epochs`` is replaced by
            ``model_epochs``).
        sac: SAC's settings (the proposal and value of SMC).
        planner_overrides: ``((name, value), ...)`` planner factory settings.
        task_overrides: ``((name, value), ...)`` task fields.
    """

    task: str = "gym:Pendulum-v1"
    planner: str = "smc_sir"
    total_steps: int = 5000
    random_steps: int = 1000
    num_samples: int = 500
    horizon: int = 10
    temperature: float | None = None
    rollouts_per_sample: int = 1
    num_members: int = 5
    hidden: tuple[int, ...] = (256, 256, 256)
    propagation: str = "ts1"
    model_epochs: int = 10
    reward_width: int = 256
    reward_depth: int = 3
    action_penalty: float | None = None
    train: TrainConfig = TrainConfig(
        holdout_fraction=0.0, bootstrap=True, normalize_targets=True
    )
    sac: sac.SACConfig = sac.SACConfig()
    planner_overrides: tuple[tuple[str, Any], ...] = ()
    task_overrides: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self):
        if self.planner not in PLANNERS:
            raise ValueError(
                f"planner must be one of {', '.join(PLANNERS)}, got {self.planner!r}"
            )
        if not 1 <= self.num_samples <= MAX_PARTICLES:
            raise ValueError(
                f"num_samples must be in [1, {MAX_PARTICLES}] (app. A.5), got "
                f"{self.num_samples}"
            )
        for name in ("total_steps", "horizon", "model_epochs", "num_members"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.random_steps < 1:
            raise ValueError(
                f"random_steps must be >= 1 (the model needs data), got "
                f"{self.random_steps}"
            )
        if self.temperature is not None and not self.temperature > 0:
            raise ValueError(f"temperature must be > 0, got {self.temperature}")

    @property
    def smc_temperature(self) -> float:
        """T: the given one, or SAC's ``b / c`` (initial ``b`` when it is learned)."""
        if self.temperature is not None:
            return float(self.temperature)
        return self.sac.entropy_weight / self.sac.reward_scale

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict."""
        out = dataclasses.asdict(self)
        out["planner_overrides"] = dict(self.planner_overrides)
        out["task_overrides"] = dict(self.task_overrides)
        return out

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> SMCPConfig:
        """Inverse of :meth:`to_dict`."""
        data = dict(data)
        train = TrainConfig(
            **{
                k: tuple(v) if isinstance(v, list) else v
                for k, v in dict(data.pop("train", {})).items()
            }
        )
        return SMCPConfig(
            train=train,
            sac=sac.SACConfig(**dict(data.pop("sac", {}))),
            hidden=tuple(data.pop("hidden", (256, 256, 256))),
            planner_overrides=_pairs(data.pop("planner_overrides", {})),
            task_overrides=_pairs(data.pop("task_overrides", {})),
            **data,
        )


def _pairs(mapping: Mapping[str, Any]) -> tuple[tuple[str, Any], ...]:
    return tuple(sorted((k, as_tuples(v)) for k, v in dict(mapping).items()))


def apply_smcp_overrides(config: SMCPConfig, settings: Iterable[str]) -> SMCPConfig:
    """Apply ``key=value`` strings to a config.

    Keys are the loop fields and ``sac.<field>``, ``train.<field>``,
    ``planner.<field>``, ``task.<field>``.

    Raises:
        ValueError: a malformed setting or an unknown key (the message names it).
    """
    nested = {"sac": sac.SACConfig, "train": TrainConfig}
    fields = {f.name for f in dataclasses.fields(SMCPConfig)} - {
        "sac",
        "train",
        "planner_overrides",
        "task_overrides",
    }
    updates: dict[str, Any] = {}
    nested_updates: dict[str, dict[str, Any]] = {name: {} for name in nested}
    planner = dict(config.planner_overrides)
    task = dict(config.task_overrides)
    for setting in settings:
        name, value = parse_assignment(setting)
        head, _, field = name.partition(".")
        if head in nested and field:
            valid = {f.name for f in dataclasses.fields(nested[head])}
            if field not in valid:
                raise ValueError(
                    f"unknown setting {name!r}; {head} settings: "
                    f"{', '.join(sorted(valid))}"
                )
            nested_updates[head][field] = value
        elif head == "planner" and field:
            planner[field] = value
        elif head == "task" and field:
            task[field] = value
        elif name in fields:
            if name == "hidden" and not isinstance(value, tuple):
                value = (value,)
            updates[name] = value
        else:
            raise ValueError(
                f"unknown setting {name!r}; valid: {', '.join(sorted(fields))}, "
                "sac.<field>, train.<field>, planner.<field>, task.<field>"
            )
    return dataclasses.replace(
        config,
        **updates,
        sac=dataclasses.replace(config.sac, **nested_updates["sac"]),
        train=dataclasses.replace(config.train, **nested_updates["train"]),
        planner_overrides=_pairs(planner),
        task_overrides=_pairs(task),
    )


class SMCPState(NamedTuple):
    """State of an SMCP run after some episodes.

    Attributes:
        episode: episodes completed (random ones included).
        steps: environment steps taken.
        pending: environment steps whose SAC updates are still to be taken.
        key: the loop's key, split once per episode.
        model: the ensemble (last fitted).
        model_opt: Adam state of the members.
        reward: the learned reward.
        reward_opt: Adam state of the reward.
        learner: SAC's state (used by SMC only).
        buffer: every transition so far.
        metrics: one dict per completed episode.
    """

    episode: int
    steps: int
    pending: int
    key: Key
    model: ProbabilisticEnsemble
    model_opt: Any
    reward: RewardModel
    reward_opt: Any
    learner: sac.SACState
    buffer: sac.TransitionBuffer
    metrics: list[dict[str, Any]]


def _nll_fn(model: ProbabilisticEnsemble, states, actions, next_states, mask):
    """Mean over members and masked rows of the Gaussian NLL of the state change."""
    mean, logvar = model.predict_all(states, actions)
    target = next_states - states
    per = 0.5 * (
        logvar + (target[None] - mean) ** 2 * jnp.exp(-logvar) + math.log(2 * math.pi)
    )
    per_row = per.sum(axis=-1).mean(axis=0)
    return jnp.sum(per_row * mask) / jnp.maximum(jnp.sum(mask), 1.0)


_NLL = eqx.filter_jit(_nll_fn)


def model_nll(
    model: ProbabilisticEnsemble,
    states: np.ndarray,
    actions: np.ndarray,
    next_states: np.ndarray,
    *,
    pad_to: int,
) -> float:
    """The ensemble's Gaussian NLL per transition (mean over members), fig. A.2.

    The rows are zero-padded to ``pad_to`` (one compile for every episode length);
    the NLL is that of :func:`vimpc.models.train.gaussian_nll`, summed over state
    dimensions and averaged over rows and members.
    """
    num = int(states.shape[0])
    size = max(pad_to, num)

    def pad(x):
        out = np.zeros((size,) + x.shape[1:], np.float32)
        out[:num] = x
        return jnp.asarray(out)

    mask = np.zeros((size,), np.float32)
    mask[:num] = 1.0
    return float(
        _NLL(model, pad(states), pad(actions), pad(next_states), jnp.asarray(mask))
    )


def _planner(config: SMCPConfig, task: Any, learner: sac.SACState) -> Any:
    overrides = dict(config.planner_overrides)
    overrides["num_samples"] = config.num_samples
    if config.planner in SMC_PLANNERS:
        overrides.setdefault("temperature", config.smc_temperature)
        # The proposal and value are replaced at every step by the current SAC
        # networks; these give the planner state its structure.
        overrides["proposal"] = TanhGaussianProposal(learner.networks.policy)
        overrides["value"] = FunctionValue(
            ScaledValue(learner.networks.value, jnp.asarray(1.0, jnp.float32))
        )
    return build_planner(
        config.planner,
        horizon=config.horizon,
        action_dim=task.action_dim,
        defaults={},
        overrides=overrides,
    )


def _action_penalty(config: SMCPConfig, task: Any) -> float:
    if config.action_penalty is not None:
        return float(config.action_penalty)
    return ACTION_PENALTY.get(getattr(task, "env_id", ""), 0.0)


def setup(config: SMCPConfig, key: Key) -> tuple[Any, Any, SMCPState]:
    """Task, planner and a fresh loop state of a config.

    Raises:
        ValueError: bad task or planner settings (one line naming them).
    """
    task = sac.make_rl_task(config.task, dict(config.task_overrides))
    if not getattr(task, "action_low", None):
        raise ValueError(
            f"task {config.task!r} has no action bounds (action_low/action_high); "
            "SMCP's reward penalty needs them"
        )
    key_model, key_reward, key_sac, key_loop = jax.random.split(key, 4)
    learner = sac.init(
        key_sac, state_dim=task.state_dim, action_dim=task.action_dim, config=config.sac
    )
    planner = _planner(config, task, learner)
    model = ensemble(
        key=key_model,
        state_dim=task.state_dim,
        action_dim=task.action_dim,
        num_members=config.num_members,
        hidden=config.hidden,
        propagation=config.propagation,
    )
    reward = reward_model(
        key=key_reward,
        state_dim=task.state_dim,
        action_low=task.action_low,
        action_high=task.action_high,
        action_penalty=_action_penalty(config, task),
        width=config.reward_width,
        depth=config.reward_depth,
    )
    train_config = dataclasses.replace(config.train, max_epochs=config.model_epochs)
    state = SMCPState(
        episode=0,
        steps=0,
        pending=0,
        key=key_loop,
        model=model,
        model_opt=init_optimizer(train_config, model),
        reward=reward,
        reward_opt=None,
        learner=learner,
        buffer=sac.TransitionBuffer.empty(task.state_dim, task.action_dim),
        metrics=[],
    )
    return task, planner, state


def _trained_arrays(state: SMCPState) -> Any:
    # The MLPs hold their activation functions: a checkpoint stores the arrays only.
    learner = state.learner
    return eqx.filter(
        (
            state.model,
            state.reward,
            learner.networks,
            learner.target_value,
            learner.step,
        ),
        eqx.is_array,
    )


def _optimiser_states(state: SMCPState) -> Any:
    return (state.model_opt, state.reward_opt, state.learner.opt_state)


def save_state(out: str | Path, state: SMCPState, config: SMCPConfig) -> None:
    """Checkpoint an SMCP run after an episode (atomically, :mod:`vimpc.rl.checkpoint`).

    The ensemble, the reward, SAC's networks, every optimiser state, the buffer, the
    loop's key and the metrics: enough for :func:`train` with ``resume=True`` to go
    on as if never stopped.
    """
    ckpt.save(
        out,
        {
            "config": config.to_dict(),
            "episode": state.episode,
            "key": state.key,
            "model": _trained_arrays(state),
            "opt_state": _optimiser_states(state),
            "buffer": {
                **state.buffer.as_dict(),
                "steps": np.asarray(state.steps),
                "pending": np.asarray(state.pending),
            },
            "metrics": state.metrics,
        },
    )
    write_json_lines(Path(out) / METRICS_FILE, state.metrics)


def load_state(out: str | Path, config: SMCPConfig, template: SMCPState) -> SMCPState:
    """The state of the SMCP run checkpointed in ``out``.

    Args:
        out: the run directory.
        config: the run's settings (checked against the checkpoint's).
        template: a fresh state of the same config (:func:`setup`, with the reward
            optimiser initialised): its static parts and shapes.

    Raises:
        ValueError: no checkpoint, a damaged one, or one of other settings (one
            line naming the file).
    """
    episode, key, arrays, opts, buffer, metrics = ckpt.load(
        out, config.to_dict(), _trained_arrays(template), _optimiser_states(template)
    )
    static = eqx.filter(
        (
            template.model,
            template.reward,
            template.learner.networks,
            template.learner.target_value,
            template.learner.step,
        ),
        eqx.is_array,
        inverse=True,
    )
    model, reward, networks, target_value, step = eqx.combine(arrays, static)
    model_opt, reward_opt, learner_opt = opts
    return SMCPState(
        episode=int(episode),
        steps=int(buffer["steps"]),
        pending=int(buffer["pending"]),
        key=key,
        model=model,
        model_opt=model_opt,
        reward=reward,
        reward_opt=reward_opt,
        learner=sac.SACState(networks, target_value, learner_opt, step),
        buffer=sac.TransitionBuffer.from_dict(buffer),
        metrics=list(metrics),
    )


def train(
    key: Key,
    config: SMCPConfig,
    *,
    out_dir: str | Path | None = None,
    resume: bool = False,
    progress_fn: Callable[[dict[str, Any]], None] | None = None,
    extra_config: dict[str, Any] | None = None,
) -> tuple[SMCPState, list[dict[str, Any]]]:
    """One run: random steps, then MPC episodes in the learned model.

    With ``out_dir``, the run is checkpointed after every episode
    (:func:`save_state`), and ``resume=True`` continues from that checkpoint with
    the same results as an uninterrupted run.

    Args:
        key: the run's key (ignored when resuming).
        config: the run's settings.
        out_dir: where ``config.json``, the checkpoint and ``metrics.jsonl`` go
            (None: nothing is written).
        resume: continue from ``out_dir``'s checkpoint.
        progress_fn: called with ``{"event": "episode", **row}`` after every episode.
        extra_config: fields stored beside the config in ``config.json``.

    Returns:
        ``(state, metrics)``: one row per episode with ``kind`` (``"random"`` or
        ``"mpc"``), ``return``, ``steps``, ``total_steps``, ``model_nll`` (of the
        episode under the model before its refit), ``normalized_ess`` and
        ``ess_per_depth`` (SMC), SAC's losses, and timings.
    """
    out = Path(out_dir) if out_dir is not None else None
    if resume and out is None:
        raise ValueError("resume needs out_dir")
    task, planner, state = setup(config, key)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        write_json(
            out / CONFIG_FILE, {"config": config.to_dict(), **(extra_config or {})}
        )
    uses_sac = config.planner in SMC_PLANNERS
    controller = smcp_controller(
        planner, task, rollouts_per_sample=config.rollouts_per_sample
    )
    act_jit = eqx.filter_jit(controller.act)
    env = make_env(task)
    train_config = dataclasses.replace(config.train, max_epochs=config.model_epochs)
    rewards = RewardTrainer(config.total_steps)
    updater = sac.Updater(config.sac, capacity=config.total_steps)
    value_scale = jnp.asarray(
        1.0 / (config.sac.reward_scale * config.smc_temperature), jnp.float32
    )
    length = int(task.episode_length)
    state = state._replace(reward_opt=rewards.init(state.reward))
    if resume:
        state = load_state(out, config, state)
    # The model is fitted after every episode that ends at or after the random steps.
    fitted = state.steps >= config.random_steps and state.episode > 0
    while state.steps < config.total_steps:
        start = time.perf_counter()
        key_next, key_episode, key_fit, key_reward, key_update = jax.random.split(
            state.key, 5
        )
        is_random = state.steps < config.random_steps
        budget = (
            config.random_steps if is_random else config.total_steps
        ) - state.steps
        infos: list[Array] = []

        def act_fn(*args, infos=infos):
            out = act_jit(*args)
            infos.append(getattr(out[2], "ess_per_depth", None))
            return out

        model = None
        if not is_random:
            model = SMCPModel(
                state.model,
                state.reward,
                state.learner.networks.policy if uses_sac else None,
                state.learner.networks.value if uses_sac else None,
                value_scale,
            )
        episode = run_host_episode(
            key_episode,
            task,
            env,
            length=min(length, budget),
            controller=None if is_random else controller,
            act_fn=None if is_random else act_fn,
            model=model,
        )
        taken = int(episode.actions.shape[0])
        row: dict[str, Any] = {
            "episode": state.episode,
            "kind": "random" if is_random else "mpc",
            "return": episode.total_return,
            "steps": taken,
            "total_steps": state.steps + taken,
        }
        if not is_random:
            row["ms_per_step_median"] = float(np.median(episode.ms_per_step))
            ess = [np.asarray(e) for e in infos if e is not None]
            if ess and config.planner in SMC_PLANNERS:
                per_step = np.stack(ess)  # [T, H]
                row["normalized_ess"] = float(
                    np.mean(
                        [
                            normalized_ess(jnp.asarray(e), config.num_samples)
                            for e in per_step
                        ]
                    )
                )
                row["ess_per_depth"] = (
                    per_step.mean(axis=0) / config.num_samples
                ).tolist()
        if fitted:
            row["model_nll"] = model_nll(
                state.model,
                episode.states[:-1],
                episode.actions,
                episode.states[1:],
                pad_to=length,
            )
        buffer = state.buffer.add_episode(
            episode.states, episode.actions, episode.rewards, episode.terminated
        )
        steps = state.steps + taken
        pending = state.pending + taken * config.sac.updates_per_step
        model, model_opt = state.model, state.model_opt
        reward, reward_opt, learner = state.reward, state.reward_opt, state.learner
        if steps >= config.random_steps:
            fit_start = time.perf_counter()
            model, model_opt, info = fit(
                key_fit,
                model,
                model_opt,
                buffer.transitions.states,
                buffer.transitions.actions,
                buffer.transitions.next_states,
                config=train_config,
                compile_fn=eqx.filter_jit,
            )
            reward, reward_opt, reward_mse = rewards.fit(
                key_reward, reward, reward_opt, buffer, epochs=config.model_epochs
            )
            fitted = True
            row.update(
                fit_loss=float(info.train_loss[-1]),
                reward_mse=reward_mse,
                fit_s=time.perf_counter() - fit_start,
            )
            if uses_sac and pending:
                update_start = time.perf_counter()
                learner, losses = updater.run(key_update, learner, buffer, pending)
                row.update(
                    losses, updates=pending, update_s=time.perf_counter() - update_start
                )
                pending = 0
        row["time_s"] = time.perf_counter() - start
        state = SMCPState(
            state.episode + 1,
            steps,
            pending,
            key_next,
            model,
            model_opt,
            reward,
            reward_opt,
            learner,
            buffer,
            state.metrics + [row],
        )
        if out is not None:
            save_state(out, state, config)
        if progress_fn is not None:
            progress_fn({"event": "episode", **row})
    return state, state.metrics


__all__ = [
    "ACTION_PENALTY",
    "MAX_PARTICLES",
    "PLANNERS",
    "LearnedProblem",
    "RewardModel",
    "RewardTrainer",
    "SMCPConfig",
    "SMCPModel",
    "SMCPState",
    "ScaledValue",
    "apply_smcp_overrides",
    "load_state",
    "model_nll",
    "reward_model",
    "save_state",
    "setup",
    "smcp_controller",
    "train",
]
