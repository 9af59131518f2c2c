"""Fitted soft value iteration: a learned cost-to-go as SMC's backward message.

SMC planning (Piché et al. 2019, https://arxiv.org/abs/1811.00353, sec. 3.3-3.4)
weighs a particle by ``V(s_{t+1}) - V(s_t)``, the log backward message of the
soft-optimal policy. SMCP learns ``V`` with SAC from its own episodes; where the task's
model is a JAX function (``task.dynamics``, ``task.cost``), the same soft value can be
learned from the model directly, over states drawn from the whole map, so that it is
right also where no episode has been (the obstacles, the corridors not yet taken).
This is fitted value iteration (Ernst, Geurts & Wehenkel 2005, "Tree-based batch mode
reinforcement learning", JMLR 6; a neural network as in Riedmiller 2005, "Neural
fitted Q iteration", ECML) on the soft Bellman backup of the maximum-entropy
formulation that SMCP's weights use (Levine 2018, https://arxiv.org/abs/1805.00909,
sec. 2.3 and 4.1), in cost units:

    Q_m(s) = sum_{i<k} gamma^i c(s_i, a_m, s_{i+1}) + gamma^k J_target(s_k),  s_0 = s
    J(s)   = -beta log( (1/M) sum_m exp(-Q_m(s) / beta) )

with each of the ``M`` actions ``a_m`` held for ``k`` model steps (``hold``, so one
backup reaches ``k`` steps ahead), ``a_0 = 0`` and the others ``N(0, s^2 I)`` with a
spread ``s`` drawn log-uniformly in ``[min_action_std, 1]`` per action and clipped to
the control box, and ``beta`` the soft temperature (``beta -> 0``: the minimum over
the actions, a hard Bellman backup). ``J`` is an MLP of the scaled state (and, for
planar tasks, a 0/1 input that says whether the position is in an obstacle, the
discontinuity that an MLP of positions alone smooths away), fitted by Adam to the
targets of a copy ``J_target`` that is refreshed every ``sync_every`` steps (the
target network of DQN, Mnih et al. 2015), with a cosine-decayed step size. The fit is on ``log(J + offset)``, so that
relative errors count the same at the goal (``J`` near 0) and in an obstacle (``J``
of 1e5); the costs must therefore be ``>= 0``.

As SMC's message for temperature ``T`` the cost-to-go becomes ``V(s) = -J(s) / T``
(:func:`smc_value`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from vimpc.io import atomic_path
from vimpc.planners.proposals import FunctionValue
from vimpc.rl.smcp import ScaledValue
from vimpc.types import CONTROL_HIGH, CONTROL_LOW, Array, Key


@dataclasses.dataclass(frozen=True)
class ValueIterationConfig:
    """Settings of :func:`fit` (docs/smcp.md has the ones measured on ``planar_nav``).

    Attributes:
        discount: ``gamma`` per model step.
        hold: ``k``, model steps each sampled action is held for in one backup.
        num_actions: ``M``, actions per state and backup (the first is 0).
        min_action_std: the smallest spread of the sampled actions (normalised units).
        uniform_actions: draw the backup actions uniformly over the control box
            instead (the uniform action prior of the SMC weights, with no zero).
        soft_temperature: ``beta`` of the soft minimum (cost units).
        batch_size: states per gradient step.
        steps: gradient steps.
        sync_every: gradient steps between refreshes of the target network.
        learning_rate: Adam's first step size, cosine-decayed to 1 % of it over
            ``steps`` (the targets are noisy: a fixed step leaves the fit moving).
        width: hidden units per layer.
        depth: hidden layers.
        offset: ``J`` is fitted as ``log(J + offset) - log(offset)``.
    """

    discount: float = 0.99
    hold: int = 8
    num_actions: int = 16
    min_action_std: float = 0.02
    uniform_actions: bool = False
    soft_temperature: float = 1.0
    batch_size: int = 512
    steps: int = 30000
    sync_every: int = 250
    learning_rate: float = 1e-3
    width: int = 256
    depth: int = 3
    offset: float = 10.0

    def __post_init__(self):
        if not 0.0 < self.discount < 1.0:
            raise ValueError(f"discount must be in (0, 1), got {self.discount}")
        for name in ("hold", "num_actions", "batch_size", "steps", "sync_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("soft_temperature", "offset", "min_action_std"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")

    def to_dict(self) -> dict[str, Any]:
        """The settings as a JSON-ready dict."""
        return dataclasses.asdict(self)


class CostToGo(eqx.Module):
    """``J(s)``: the learned soft cost-to-go of one state, in cost units.

    Attributes:
        mlp: ``features -> log((J + offset) / offset)``.
        state_scale: ``[nx]`` float32, the state is divided by it.
        offset: see :class:`ValueIterationConfig`.
        flag_fn: ``state[nx] -> bool``, an extra 0/1 input (e.g. in an obstacle), or
            None.
    """

    mlp: eqx.nn.MLP
    state_scale: Array
    offset: float = eqx.field(static=True)
    flag_fn: Callable[[Array], Array] | None = eqx.field(static=True, default=None)

    def features(self, state: Array) -> Array:
        """The network's input for one ``state[nx]``."""
        scaled = state / self.state_scale
        if self.flag_fn is None:
            return scaled
        flag = self.flag_fn(state).astype(state.dtype)
        return jnp.concatenate([scaled, flag[None]])

    def log_cost(self, state: Array) -> Array:
        """``log((J + offset) / offset)`` of one state (what the fit regresses)."""
        return self.mlp(self.features(state))[0]

    def __call__(self, state: Array) -> Array:
        """``J(state)``, a scalar."""
        return self.offset * jnp.expm1(self.log_cost(state))


def init(
    *,
    state_dim: int,
    state_scale: Any,
    config: ValueIterationConfig,
    flag_fn: Callable[[Array], Array] | None = None,
    key: Key,
) -> CostToGo:
    """A cost-to-go network, ``J = 0`` everywhere at the start up to the init's noise.

    Args:
        state_dim: nx.
        state_scale: ``[nx]`` typical magnitude of each state coordinate.
        config: width, depth and offset.
        flag_fn: an optional 0/1 input (see :class:`CostToGo`).
        key: the weights' initialisation.

    Returns:
        The network.
    """
    scale = jnp.asarray(state_scale, jnp.float32)
    if scale.shape != (state_dim,) or not bool(jnp.all(scale > 0)):
        raise ValueError(
            f"state_scale must be {state_dim} positive numbers, got {state_scale!r}"
        )
    mlp = eqx.nn.MLP(
        state_dim + (flag_fn is not None),
        1,
        config.width,
        config.depth,
        activation=jax.nn.silu,
        key=key,
    )
    return CostToGo(mlp, scale, float(config.offset), flag_fn)


def sample_actions(
    key: Key,
    num_actions: int,
    action_dim: int,
    min_action_std: float,
    uniform: bool = False,
) -> Array:
    """``[M, nu]`` backup actions: 0, then ``N(0, s^2 I)`` with log-uniform ``s``, clipped.

    Costs that charge the control (``0.2 ||50 u||^2`` on ``planar_nav``) make the
    cheap actions small; a log-uniform spread reaches both those and full thrust.
    With ``uniform`` the actions are uniform over the control box instead.
    """
    if uniform:
        return jax.random.uniform(
            key, (num_actions, action_dim), minval=CONTROL_LOW, maxval=CONTROL_HIGH
        )
    key_spread, key_noise = jax.random.split(key)
    spread = jnp.exp(
        jax.random.uniform(
            key_spread, (num_actions, 1), minval=math.log(min_action_std), maxval=0.0
        )
    )
    actions = spread * jax.random.normal(key_noise, (num_actions, action_dim))
    return jnp.clip(actions, CONTROL_LOW, CONTROL_HIGH).at[0].set(0.0)


def soft_backup(
    key: Key,
    cost_to_go: Callable[[Array], Array],
    task: Any,
    state: Array,
    actions: Array,
    *,
    discount: float,
    hold: int,
    soft_temperature: float,
) -> Array:
    """The soft Bellman target ``J(s)`` of the module docstring for one state.

    Args:
        key: the model's noise (split per action and step).
        cost_to_go: ``J_target``, a function of one state.
        task: a JAX task (``dynamics(key, s, a)``, ``cost(s, a, s')``).
        state: ``[nx]``.
        actions: ``[M, nu]``, each held for ``hold`` steps.
        discount: ``gamma``.
        hold: ``k``.
        soft_temperature: ``beta``.

    Returns:
        The target, a scalar in cost units.
    """

    def q_value(key_action, action):
        def step(carry, key_step):
            current, total, weight = carry
            nxt = task.dynamics(key_step, current, action)
            total = total + weight * task.cost(current, action, nxt)
            return (nxt, total, weight * discount), None

        zero = jnp.zeros((), state.dtype)
        (last, total, weight), _ = jax.lax.scan(
            step,
            (state, zero, jnp.ones((), state.dtype)),
            jax.random.split(key_action, hold),
        )
        return total + weight * cost_to_go(last)

    q = jax.vmap(q_value)(jax.random.split(key, actions.shape[0]), actions)
    num = math.log(actions.shape[0])
    return -soft_temperature * (jax.nn.logsumexp(-q / soft_temperature) - num)


def fit(
    key: Key,
    task: Any,
    sample_states: Callable[[Key, int], Array],
    *,
    config: ValueIterationConfig = ValueIterationConfig(),
    state_scale: Any,
    flag_fn: Callable[[Array], Array] | None = None,
    progress_fn: Callable[[int, float], None] | None = None,
    log_every: int = 1000,
) -> tuple[CostToGo, dict[str, Any]]:
    """Learn ``J`` for ``task`` by fitted soft value iteration.

    Args:
        key: initialisation, states, actions and model noise.
        task: a JAX task with costs ``>= 0``.
        sample_states: ``(key, B) -> states[B, nx]``, the states to fit on (the
            whole region the planner may visit).
        config: the settings.
        state_scale: ``[nx]`` typical magnitude of each state coordinate.
        flag_fn: an optional 0/1 input of the network (see :class:`CostToGo`).
        progress_fn: called on the host every ``log_every`` steps with the step
            and the loss.
        log_every: see ``progress_fn``.

    Returns:
        ``(J, history)``: the target network at the end and ``{"step": [...],
        "loss": [...], "wall_s": ...}``.
    """
    key_init, key_loop = jax.random.split(key)
    net = init(
        state_dim=task.state_dim,
        state_scale=state_scale,
        config=config,
        flag_fn=flag_fn,
        key=key_init,
    )
    optimizer = optax.adam(
        optax.cosine_decay_schedule(config.learning_rate, config.steps, alpha=0.01)
    )
    opt_state = optimizer.init(eqx.filter(net, eqx.is_array))
    log_offset = math.log(config.offset)

    @eqx.filter_jit
    def train_step(net, target, opt_state, key):
        key_states, key_actions, key_model = jax.random.split(key, 3)
        states = sample_states(key_states, config.batch_size)
        actions = jax.vmap(
            lambda k: sample_actions(
                k,
                config.num_actions,
                task.action_dim,
                config.min_action_std,
                config.uniform_actions,
            )
        )(jax.random.split(key_actions, config.batch_size))
        targets = jax.vmap(
            lambda k, s, a: soft_backup(
                k,
                target,
                task,
                s,
                a,
                discount=config.discount,
                hold=config.hold,
                soft_temperature=config.soft_temperature,
            )
        )(jax.random.split(key_model, config.batch_size), states, actions)
        # Costs >= 0 make J >= 0; the clip only guards the log against the init.
        labels = jnp.log(jnp.maximum(targets, 0.0) + config.offset) - log_offset
        labels = jax.lax.stop_gradient(labels)

        def loss_fn(model):
            return jnp.mean((jax.vmap(model.log_cost)(states) - labels) ** 2)

        loss, grads = eqx.filter_value_and_grad(loss_fn)(net)
        # optax's bias correction raises a Python float to an int32 count.
        with jax.numpy_dtype_promotion("standard"):
            updates, opt_state = optimizer.update(grads, opt_state)
        return eqx.apply_updates(net, updates), opt_state, loss

    target = net
    history: dict[str, Any] = {"step": [], "loss": []}
    start = time.perf_counter()
    for step, key_step in enumerate(jax.random.split(key_loop, config.steps)):
        net, opt_state, loss = train_step(net, target, opt_state, key_step)
        if (step + 1) % config.sync_every == 0:
            target = net
        if step % log_every == 0 or step == config.steps - 1:
            value = float(loss)
            if not math.isfinite(value):
                raise FloatingPointError(
                    f"value iteration diverged: loss {value} at step {step}"
                )
            history["step"].append(step)
            history["loss"].append(value)
            if progress_fn is not None:
                progress_fn(step, value)
    history["wall_s"] = time.perf_counter() - start
    return net, history


def smc_value(cost_to_go: CostToGo, temperature: float) -> FunctionValue:
    """``V(s) = -J(s) / T``: the cost-to-go as the SMC planners' value at ``T``.

    Raises:
        ValueError: a temperature that is not > 0.
    """
    if not temperature > 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    scale = jnp.asarray(-1.0 / temperature, jnp.float32)
    return FunctionValue(ScaledValue(cost_to_go, scale))


def save(path: Any, cost_to_go: CostToGo) -> None:
    """Write the network's arrays to ``path`` atomically (equinox serialisation)."""
    with atomic_path(path) as tmp:
        eqx.tree_serialise_leaves(tmp, cost_to_go)


def load(path: Any, like: CostToGo) -> CostToGo:
    """The network saved by :func:`save`, into the structure of ``like``."""
    return eqx.tree_deserialise_leaves(path, like)


def grid_values(cost_to_go: CostToGo, states: Any) -> np.ndarray:
    """``J`` of ``states[..., nx]`` as a NumPy array (for reports and figures)."""
    states = jnp.asarray(states, jnp.float32)
    flat = states.reshape(-1, states.shape[-1])
    return np.asarray(jax.vmap(cost_to_go)(flat)).reshape(states.shape[:-1])
