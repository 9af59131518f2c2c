"""Training of probabilistic ensembles: Gaussian NLL, bootstraps, early stopping.

PETS (Chua et al. 2018, https://arxiv.org/abs/1805.12114, app. A.1) as set up by
Okada & Taniguchi 2019 (https://arxiv.org/abs/1907.04202, table 4): each member
minimises the Gaussian negative log-likelihood of the state change on its own
bootstrap of the data, plus ``bound_weight * (sum max_logvar - sum min_logvar)`` (which
keeps the learned log-variance limits tight) and an L2 weight decay per layer; Adam
with learning rate 1e-3 and batches of 160. A hold-out split gives the mean squared
error of every member after each epoch; training stops when no member improved by
``min_improvement`` (relative) for ``patience`` epochs, and each member's best
parameters are kept (mbrl-lib ``ModelTrainer``).

The functions here are pure; :func:`fit` runs the epoch loop on the host and takes a
``compile_fn`` (pass ``eqx.filter_jit``) so that the caller decides what is compiled.
The data stay NumPy on the host; every jitted call sees fixed shapes (one batch
``[E, batch, in]``, one hold-out chunk), so a growing replay buffer never retraces.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from vimpc.models.ensemble import Member, ProbabilisticEnsemble
from vimpc.models.normalizer import STD_FLOOR, Normalizer
from vimpc.types import Array, Key

#: PETS's per-layer weight decay (input layer first).
PETS_WEIGHT_DECAY = (2.5e-5, 5e-5, 7.5e-5, 7.5e-5, 1e-4)
_LOG_2PI = math.log(2.0 * math.pi)
_HOLDOUT_CHUNK = 1024


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Settings of one model fit (table 4 of Okada & Taniguchi 2019).

    Attributes:
        learning_rate: Adam's step size.
        batch_size: examples per member per step.
        max_epochs: upper limit of epochs per fit.
        patience: epochs without improvement before stopping.
        min_improvement: relative hold-out improvement that counts.
        holdout_fraction: share of the data held out for early stopping.
        max_holdout: upper limit of hold-out examples.
        weight_decay: L2 coefficients per layer (the last one repeats).
        bound_weight: weight of the log-variance bound regulariser.
        bootstrap: train each member on its own bootstrap (else the same data).
        normalize_targets: standardise the state changes (per dimension, on the
            training split) and let the members predict them in those units; PETS
            does not (False), but with large, unevenly scaled changes (MuJoCo joint
            velocities under widened torques) a few hundred steps from the PETS
            initialisation do not fit them otherwise.
        fixed_holdout: hold out the same transitions in every fit (transition ``i``
            iff ``frac((i + 1) * golden) < holdout_fraction``: about that share of
            every episode) instead of a fresh random split per fit. With a fresh
            split, a refit's hold-out is mostly data the previous fit trained on, so
            the starting parameters score best and a small data set never updates
            the model (early stopping at ``patience`` every time).
    """

    learning_rate: float = 1e-3
    batch_size: int = 160
    max_epochs: int = 50
    patience: int = 5
    min_improvement: float = 0.01
    holdout_fraction: float = 0.1
    max_holdout: int = 5000
    weight_decay: tuple[float, ...] = PETS_WEIGHT_DECAY
    bound_weight: float = 0.01
    bootstrap: bool = True
    normalize_targets: bool = False
    fixed_holdout: bool = False

    def __post_init__(self):
        if self.batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {self.batch_size}")
        if self.max_epochs < 1:
            raise ValueError(f"max_epochs must be >= 1, got {self.max_epochs}")
        if not 0.0 <= self.holdout_fraction < 1.0:
            raise ValueError(
                f"holdout_fraction must be in [0, 1), got {self.holdout_fraction}"
            )
        if self.learning_rate <= 0:
            raise ValueError(f"learning_rate must be > 0, got {self.learning_rate}")


class FitInfo(NamedTuple):
    """What one fit did.

    Attributes:
        epochs: epochs run.
        train_loss: mean training loss per epoch ``[epochs]``.
        holdout_mse: best hold-out MSE per member ``[E]`` (NaN without hold-out).
        num_train: training examples.
        num_holdout: hold-out examples.
    """

    epochs: int
    train_loss: np.ndarray
    holdout_mse: np.ndarray
    num_train: int
    num_holdout: int


def gaussian_nll(mean: Array, logvar: Array, target: Array) -> Array:
    """Mean over the batch of the Gaussian negative log-likelihood (summed over dims).

    ``0.5 * sum_d [logvar_d + (y_d - mu_d)^2 / exp(logvar_d) + log(2 pi)]`` per example.

    Args:
        mean: ``[B, nx]`` predicted mean.
        logvar: ``[B, nx]`` predicted log-variance.
        target: ``[B, nx]`` observed values.

    Returns:
        ``[]`` the average NLL per example.
    """
    per = 0.5 * (logvar + (target - mean) ** 2 * jnp.exp(-logvar) + _LOG_2PI)
    return per.sum(axis=-1).mean()


def member_loss(member: Member, x: Array, y: Array, config: TrainConfig) -> Array:
    """NLL + bound regulariser + weight decay of a member on ``x[B, in], y[B, nx]``."""
    mean, logvar = member(x)
    loss = gaussian_nll(mean, logvar, y)
    loss = loss + config.bound_weight * (
        member.max_logvar.sum() - member.min_logvar.sum()
    )
    decay = config.weight_decay
    for i, w in enumerate(member.weights):
        coef = decay[min(i, len(decay) - 1)] if decay else 0.0
        loss = loss + coef * 0.5 * jnp.sum(w**2)
    return loss


def make_optimizer(config: TrainConfig) -> optax.GradientTransformation:
    """Adam with the configured learning rate."""
    return optax.adam(config.learning_rate)


def init_optimizer(config: TrainConfig, model: ProbabilisticEnsemble) -> Any:
    """Adam state over the members' parameters."""
    return make_optimizer(config).init(eqx.filter(model.members, eqx.is_inexact_array))


def train_step(
    members: Member, opt_state: Any, x: Array, y: Array, config: TrainConfig
) -> tuple[Member, Any, Array]:
    """One Adam step of every member on its own batch ``x[E, B, in], y[E, B, nx]``.

    Returns:
        ``(members, opt_state, loss[E])``.
    """

    def total(m):
        losses = eqx.filter_vmap(lambda mi, xi, yi: member_loss(mi, xi, yi, config))(
            m, x, y
        )
        return losses.sum(), losses

    (_, losses), grads = eqx.filter_value_and_grad(total, has_aux=True)(members)
    # optax's bias correction mixes a Python float with an int32 count, which the
    # strict promotion mode of the test suite rejects; the result is float32 anyway.
    with jax.numpy_dtype_promotion("standard"):
        updates, opt_state = make_optimizer(config).update(
            grads, opt_state, eqx.filter(members, eqx.is_inexact_array)
        )
    return eqx.apply_updates(members, updates), opt_state, losses


def holdout_sse(
    members: Member, output: Normalizer, x: Array, y: Array, mask: Array
) -> Array:
    """Per-member sum of squared mean errors ``[E]`` on ``x[C, in]`` (masked rows).

    ``y`` are state changes in state units; the members' outputs are mapped back
    through the output normaliser ``output`` first.
    """
    mean, _ = eqx.filter_vmap(lambda m: m(x))(members)
    err = ((output.denormalize(mean) - y[None]) ** 2).sum(axis=-1)
    return (err * mask[None]).sum(axis=-1)


def select_members(improved: Array, new: Member, old: Member) -> Member:
    """``new`` for the members where ``improved[E]``, ``old`` elsewhere."""

    def pick(a, b):
        cond = improved.reshape((-1,) + (1,) * (a.ndim - 1))
        return jnp.where(cond, a, b)

    return jax.tree.map(pick, new, old)


def transitions(
    model: ProbabilisticEnsemble,
    states: np.ndarray,
    actions: np.ndarray,
    next_states: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Unnormalised inputs ``[B, F + nu]`` and delta targets ``[B, nx]`` of the data."""
    states = np.asarray(states, np.float32)
    next_states = np.asarray(next_states, np.float32)
    if states.ndim != 2 or states.shape[1] != model.state_dim:
        raise ValueError(
            f"states must have shape [B, {model.state_dim}], got shape {states.shape}"
        )
    if next_states.shape != states.shape:
        raise ValueError(
            f"next_states shape {next_states.shape} != states shape {states.shape}"
        )
    actions = np.asarray(actions, np.float32)
    if actions.shape != (states.shape[0], model.action_dim):
        raise ValueError(
            f"actions must have shape [{states.shape[0]}, {model.action_dim}], got "
            f"shape {actions.shape}"
        )
    if model.feature_fn is None:
        feats = states
    else:
        # Pad to a power of two so that a growing data set compiles log2(B) times.
        num = states.shape[0]
        size = 1 << max(0, (num - 1).bit_length())
        padded = np.concatenate(
            [states, np.zeros((size - num, states.shape[1]), np.float32)]
        )
        feats = np.asarray(_batched_features(model.feature_fn)(jnp.asarray(padded)))[
            :num
        ]
    inputs = np.concatenate([feats, actions], axis=1).astype(np.float32)
    return inputs, next_states - states


@functools.lru_cache(maxsize=32)
def _batched_features(feature_fn: Callable) -> Callable:
    return jax.jit(jax.vmap(feature_fn))


_GOLDEN = 0.6180339887498949


def fixed_split(
    num: int, fraction: float, max_holdout: int
) -> tuple[np.ndarray, np.ndarray]:
    """A split of ``num`` transitions that only grows with the data.

    Transition ``i`` is held out iff ``frac((i + 1) * golden) < fraction`` (an
    equidistributed sequence: about that share of any run of transitions), up to the
    first ``max_holdout`` such; no hold-out if it would leave no training data.

    Returns:
        ``(holdout_idx, train_idx)`` sorted int64 index arrays.
    """
    index = np.arange(num)
    held = np.mod((index + 1) * _GOLDEN, 1.0) < fraction
    held &= np.cumsum(held) <= max_holdout
    if held.all():
        held[:] = False
    return index[held], index[~held]


def _rng(key: Key) -> np.random.Generator:
    return np.random.default_rng(np.asarray(jax.random.key_data(key)).astype(np.uint32))


def fit(
    key: Key,
    model: ProbabilisticEnsemble,
    opt_state: Any,
    states: np.ndarray,
    actions: np.ndarray,
    next_states: np.ndarray,
    *,
    config: TrainConfig = TrainConfig(),
    compile_fn: Callable = lambda f: f,
) -> tuple[ProbabilisticEnsemble, Any, FitInfo]:
    """Fit the normaliser and then the members on transitions ``(s, a, s')``.

    Args:
        key: randomness of the split, the bootstraps and the batch order.
        model: the ensemble to train (its current weights are the starting point).
        opt_state: from :func:`init_optimizer` (carried over between fits).
        states: ``[B, nx]``.
        actions: ``[B, nu]`` normalised.
        next_states: ``[B, nx]``.
        config: the training settings.
        compile_fn: applied to the step functions; pass ``eqx.filter_jit``.

    Returns:
        ``(model, opt_state, info)`` with each member's best hold-out parameters.

    Raises:
        ValueError: no data, or shapes that do not fit the model.
    """
    if len(states) == 0:
        raise ValueError(
            "cannot fit the model: the replay buffer is empty (0 transitions)"
        )
    inputs, targets = transitions(model, states, actions, next_states)
    num = inputs.shape[0]
    rng = _rng(key)
    order = rng.permutation(num)
    num_holdout = min(int(num * config.holdout_fraction), config.max_holdout)
    if num - num_holdout < 1:
        num_holdout = 0
    holdout_idx, train_idx = order[:num_holdout], order[num_holdout:]
    if config.fixed_holdout:
        holdout_idx, train_idx = fixed_split(
            num, config.holdout_fraction, config.max_holdout
        )
        num_holdout = holdout_idx.size
    # Moments on the host (NumPy): eager JAX ops would compile anew for every size.
    mean = inputs[train_idx].mean(axis=0, dtype=np.float64)
    std = inputs[train_idx].std(axis=0, dtype=np.float64)
    std = np.where(std < STD_FLOOR, 1.0, std)
    normalizer = Normalizer(
        jnp.asarray(mean, jnp.float32), jnp.asarray(std, jnp.float32)
    )
    if config.normalize_targets:
        y_mean = targets[train_idx].mean(axis=0, dtype=np.float64)
        y_std = targets[train_idx].std(axis=0, dtype=np.float64)
        y_std = np.where(y_std < STD_FLOOR, 1.0, y_std)
    else:
        y_mean = np.zeros(targets.shape[1])
        y_std = np.ones(targets.shape[1])
    output = Normalizer(
        jnp.asarray(y_mean, jnp.float32), jnp.asarray(y_std, jnp.float32)
    )
    model = eqx.tree_at(
        lambda m: (m.normalizer, m.output_normalizer), model, (normalizer, output)
    )
    x_all = ((inputs - mean) / std).astype(np.float32)
    # The members learn standardised changes; the hold-out is scored in state units.
    y_all = ((targets - y_mean) / y_std).astype(np.float32)
    y_raw = targets.astype(np.float32)

    num_members = model.num_members
    num_train = train_idx.size
    if config.bootstrap:
        boots = train_idx[rng.integers(0, num_train, size=(num_members, num_train))]
    else:
        boots = np.broadcast_to(train_idx, (num_members, num_train))
    batch = config.batch_size
    num_batches = max(1, math.ceil(num_train / batch))

    # Module-level functions (not closures), so that a jit cache keyed on the function
    # is hit by every later fit: the config is a hashable static argument.
    step_fn = compile_fn(train_step)
    sse_fn = compile_fn(holdout_sse)
    select_fn = compile_fn(select_members)

    def evaluate(members) -> np.ndarray:
        total = np.zeros((num_members,), np.float64)
        for start in range(0, num_holdout, _HOLDOUT_CHUNK):
            idx = holdout_idx[start : start + _HOLDOUT_CHUNK]
            pad = _HOLDOUT_CHUNK - idx.size
            mask = np.concatenate(
                [np.ones(idx.size, np.float32), np.zeros(pad, np.float32)]
            )
            idx = np.concatenate([idx, np.full(pad, idx[0])])
            total += np.asarray(
                sse_fn(members, output, x_all[idx], y_raw[idx], mask), np.float64
            )
        return total / max(num_holdout, 1) / model.state_dim

    members = model.members
    best = members
    best_mse = evaluate(members) if num_holdout else np.full((num_members,), np.nan)
    stale = 0
    losses = []
    epochs_run = 0
    for epoch in range(1, config.max_epochs + 1):
        epochs_run = epoch
        perm = np.stack([rng.permutation(num_train) for _ in range(num_members)])
        shuffled = np.take_along_axis(boots, perm, axis=1)
        # Wrap around so that every batch is full: fixed shapes, no retrace.
        total = num_batches * batch
        reps = math.ceil(total / num_train)
        shuffled = np.tile(shuffled, (1, reps))[:, :total].reshape(
            num_members, num_batches, batch
        )
        epoch_loss = 0.0
        for b in range(num_batches):
            idx = shuffled[:, b]
            members, opt_state, loss = step_fn(
                members, opt_state, x_all[idx], y_all[idx], config
            )
            epoch_loss += float(np.mean(np.asarray(loss)))
        losses.append(epoch_loss / num_batches)
        if not num_holdout:
            best = members
            continue
        mse = evaluate(members)
        improved = (best_mse - mse) / np.maximum(
            best_mse, 1e-12
        ) > config.min_improvement
        if improved.any():
            best = select_fn(jnp.asarray(improved), members, best)
            best_mse = np.where(improved, mse, best_mse)
            stale = 0
        else:
            stale += 1
            if stale >= config.patience:
                break
    model = eqx.tree_at(lambda m: m.members, model, best)
    info = FitInfo(
        epochs=epochs_run,
        train_loss=np.asarray(losses),
        holdout_mse=np.asarray(best_mse),
        num_train=int(num_train),
        num_holdout=int(num_holdout),
    )
    return model, opt_state, info
