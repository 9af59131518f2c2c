"""Probabilistic ensemble dynamics with trajectory sampling (PE-TS).

Chua et al., *Deep Reinforcement Learning in a Handful of Trials using Probabilistic
Dynamics Models* (PETS), NeurIPS 2018, https://arxiv.org/abs/1805.12114, sec. 4-5,
as used by Okada & Taniguchi 2019 (https://arxiv.org/abs/1907.04202, sec. 2.1, app. H):
the posterior over dynamics parameters is approximated by E independently trained
networks, ``p_D(theta) ~ 1/E sum_i delta(theta - theta_i)``.

Each member is an MLP (default 4 x 200, SiLU/swish) from the normalised input
``(features(s), a)`` to the mean and log-variance of the state change ``s' - s``; the
log-variance is soft-bounded by a learned maximum and minimum (PETS app. A.1):

    logvar = max - softplus(max - raw);  logvar = min + softplus(logvar - min).

The members work in the units of the output normaliser (``delta = mu + sigma z``:
identity unless the fit standardises the targets, ``TrainConfig.normalize_targets``);
:meth:`ProbabilisticEnsemble.predict_members` returns state units.

Propagation (PETS sec. 5) over a batch of ``R`` rows (sequence-major, ``row = n * P +
p``):

* ``"ts1"``: every row's member is re-drawn at every step. It is done as a fresh
  random permutation of the rows per step (:func:`vimpc.noise.permutation`), so
  that each member gets one contiguous block of ``R / E`` rows and every layer is
  one batched matmul ``[E, R/E, in] x [E, in, out]``; no per-row gather of weights.
* ``"tsinf"``: the same, but the permutation is drawn once per rollout by
  :meth:`ProbabilisticEnsemble.init_rollout` (member fixed per row). For sequential
  steps whose rows a planner resamples (SMC), :meth:`ProbabilisticEnsemble.init_step`
  draws the same assignment as one member per row (a :class:`MemberAssignment`) that
  can be resampled along with the rows; such rows need not fill E equal blocks, so
  every member predicts every row and each row keeps its own member's prediction
  (E times the work of a block).
* ``"expectation"``: every member predicts every row and the mean of their means is
  used (deterministic).

For ``ts1`` and ``tsinf`` the next state is sampled from the member's Gaussian unless
``deterministic``. Rows that do not fill the last block are padded with duplicates
and dropped afterwards, so any R works.

``matmul_dtype="bfloat16"`` makes the predictions (the planner's rollouts) multiply
in bfloat16 with float32 accumulation; weights, biases, activations and the
training loss stay float32 (training calls the members directly). Its speed and its
effect on planning cost are measured in docs/speed.md.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp

from vimpc import noise as base_noise
from vimpc.models.normalizer import Normalizer
from vimpc.types import Array, Key

PROPAGATIONS = ("ts1", "tsinf", "expectation")
MATMUL_DTYPES = ("float32", "bfloat16")
#: PETS's initial log-variance bounds.
INIT_MAX_LOGVAR = 0.5
INIT_MIN_LOGVAR = -10.0

FeatureFn = Callable[[Array], Array]


def bound_logvar(raw: Array, max_logvar: Array, min_logvar: Array) -> Array:
    """Soft-bound a raw log-variance between learned limits (PETS app. A.1).

    Args:
        raw: ``[..., nx]`` unbounded network output.
        max_logvar: ``[nx]`` learned upper limit.
        min_logvar: ``[nx]`` learned lower limit.

    Returns:
        ``[..., nx]`` log-variance in ``(min_logvar, max_logvar)`` (up to rounding).
    """
    shape = (1,) * (raw.ndim - 1) + max_logvar.shape
    hi, lo = max_logvar.reshape(shape), min_logvar.reshape(shape)
    logvar = hi - jax.nn.softplus(hi - raw)
    return lo + jax.nn.softplus(logvar - lo)


class MemberAssignment(NamedTuple):
    """The TS∞ member of each row, the per-row rollout state of sequential steps.

    Attributes:
        members: ``[R]`` int32, the member index of each row.
    """

    members: Array


class Member(eqx.Module):
    """One probabilistic network: ``[B, in]`` -> mean and log-variance ``[B, nx]``.

    Attributes:
        weights: per layer ``[in, out]`` float32.
        biases: per layer ``[out]`` float32.
        max_logvar: ``[nx]`` learned upper log-variance limit.
        min_logvar: ``[nx]`` learned lower log-variance limit.
    """

    weights: tuple[Array, ...]
    biases: tuple[Array, ...]
    max_logvar: Array
    min_logvar: Array

    def __init__(self, in_dim: int, out_dim: int, hidden: Sequence[int], *, key: Key):
        sizes = (in_dim, *hidden, 2 * out_dim)
        keys = jax.random.split(key, len(sizes) - 1)
        weights, biases = [], []
        for key_layer, fan_in, fan_out in zip(keys, sizes[:-1], sizes[1:], strict=True):
            # Truncated normal with std 1 / (2 sqrt(fan_in)), the PETS initialisation.
            std = 1.0 / (2.0 * fan_in**0.5)
            w = std * jax.random.truncated_normal(
                key_layer, -2.0, 2.0, (fan_in, fan_out)
            )
            weights.append(w.astype(jnp.float32))
            biases.append(jnp.zeros((fan_out,), jnp.float32))
        self.weights = tuple(weights)
        self.biases = tuple(biases)
        self.max_logvar = jnp.full((out_dim,), INIT_MAX_LOGVAR, jnp.float32)
        self.min_logvar = jnp.full((out_dim,), INIT_MIN_LOGVAR, jnp.float32)

    def __call__(self, x: Array, matmul_dtype: str = "float32") -> tuple[Array, Array]:
        """Mean and bounded log-variance ``[B, nx]`` of the inputs ``[B, in]``.

        ``matmul_dtype="bfloat16"`` multiplies in bfloat16, accumulating in float32.
        """
        h = x
        last = len(self.weights) - 1
        operand = jnp.dtype(matmul_dtype)
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = jnp.matmul(
                h.astype(operand), w.astype(operand), preferred_element_type=h.dtype
            )
            h = h + b.reshape((1,) * (h.ndim - 1) + b.shape)
            if i < last:
                h = jax.nn.silu(h)
        mean, raw = jnp.split(h, 2, axis=-1)
        return mean, bound_logvar(raw, self.max_logvar, self.min_logvar)


class ProbabilisticEnsemble(eqx.Module):
    """E probabilistic members predicting the state change, with TS1/TS∞/expectation.

    Implements the batched :class:`vimpc.types.Model` protocol.

    Attributes:
        members: a :class:`Member` whose leaves are stacked over ``[E, ...]``.
        normalizer: input normaliser over ``feature_dim + action_dim`` features.
        output_normalizer: scale of the state change ``[nx]`` (the members predict
            ``(delta - mean) / std``; identity when the targets are not
            standardised).
        state_dim: static nx.
        action_dim: static nu.
        num_members: static E.
        propagation: static, one of ``PROPAGATIONS``.
        deterministic: static; if True, TS1/TS∞ use the member's mean (no noise).
        feature_fn: static ``state[nx] -> features[F]`` (e.g. sin/cos of angles), or
            None for the state itself.
        matmul_dtype: static, ``"float32"`` or ``"bfloat16"`` for the matmuls of
            the predictions (float32 accumulation).
    """

    members: Member
    normalizer: Normalizer
    output_normalizer: Normalizer
    state_dim: int = eqx.field(static=True)
    action_dim: int = eqx.field(static=True)
    num_members: int = eqx.field(static=True)
    propagation: str = eqx.field(static=True, default="ts1")
    deterministic: bool = eqx.field(static=True, default=False)
    feature_fn: FeatureFn | None = eqx.field(static=True, default=None)
    matmul_dtype: str = eqx.field(static=True, default="float32")

    def __check_init__(self):
        if self.propagation not in PROPAGATIONS:
            raise ValueError(
                f"propagation must be one of {PROPAGATIONS}, got {self.propagation!r}"
            )
        if self.matmul_dtype not in MATMUL_DTYPES:
            raise ValueError(
                f"matmul_dtype must be one of {MATMUL_DTYPES}, got {self.matmul_dtype!r}"
            )

    # -- inputs -----------------------------------------------------------------

    def features(self, states: Array) -> Array:
        """Model features ``[..., F]`` of ``states[..., nx]``."""
        if self.feature_fn is None:
            return states
        flat = states.reshape((-1, self.state_dim))
        out = jax.vmap(self.feature_fn)(flat)
        return out.reshape(states.shape[:-1] + out.shape[-1:])

    def inputs(self, states: Array, actions: Array) -> Array:
        """Normalised network inputs ``[..., F + nu]``."""
        x = jnp.concatenate(
            [self.features(states), actions.astype(states.dtype)], axis=-1
        )
        return self.normalizer.normalize(x)

    def check_batch(self, states: Array, actions: Array) -> None:
        """Raise a ValueError naming the shape unless ``[R, nx]`` and ``[R, nu]``."""
        if states.ndim != 2 or states.shape[-1] != self.state_dim:
            raise ValueError(
                f"states must have shape [R, {self.state_dim}] for this model, "
                f"got shape "
                f"{tuple(states.shape)}"
            )
        if actions.shape != (states.shape[0], self.action_dim):
            raise ValueError(
                f"actions must have shape [{states.shape[0]}, {self.action_dim}], got "
                f"shape {tuple(actions.shape)}"
            )

    # -- predictions ------------------------------------------------------------

    def predict_members(self, x: Array) -> tuple[Array, Array]:
        """Per-member mean and log-variance ``[E, B, nx]`` of inputs ``x[E, B, in]``.

        In state units: the members' standardised outputs are mapped back through
        :attr:`output_normalizer` (``mean * std + mu``, ``logvar + 2 log std``).
        """
        # float32 calls each member with its input alone, so any member module works.
        extra = () if self.matmul_dtype == "float32" else (self.matmul_dtype,)
        mean, logvar = eqx.filter_vmap(lambda m, xi: m(xi, *extra))(self.members, x)
        out = self.output_normalizer
        log_scale = 2.0 * jnp.log(out.std).reshape((1,) * (logvar.ndim - 1) + (-1,))
        return out.denormalize(mean), logvar + log_scale

    def predict_all(self, states: Array, actions: Array) -> tuple[Array, Array]:
        """Every member on every row: delta mean and log-variance ``[E, R, nx]``."""
        self.check_batch(states, actions)
        x = self.inputs(states, actions)
        x = jnp.broadcast_to(x[None], (self.num_members,) + x.shape)
        return self.predict_members(x)

    # -- the Model protocol -------------------------------------------------------

    def _padded_rows(self, num_rows: int) -> int:
        return -(-num_rows // self.num_members) * self.num_members

    def init_rollout(self, key: Key, num_rows: int) -> Array | None:
        """TS∞: a fixed row permutation ``[R_pad]`` int32 (member = position // block).

        Args:
            key: randomness of the assignment.
            num_rows: R, rows of the rollout.

        Returns:
            The permutation for ``"tsinf"``, else None.
        """
        if self.propagation != "tsinf":
            return None
        return base_noise.permutation(key, self._padded_rows(num_rows))

    def init_step(self, key: Key, num_rows: int) -> MemberAssignment | None:
        """TS∞: each row's member, the assignment :meth:`init_rollout` draws.

        Args:
            key: randomness of the assignment (the same key gives the members of
                :meth:`init_rollout`'s permutation).
            num_rows: R, rows of the sequential steps.

        Returns:
            The :class:`MemberAssignment` for ``"tsinf"``, else None.
        """
        if self.propagation != "tsinf":
            return None
        perm = self.init_rollout(key, num_rows)
        # Row r sits at position argsort(perm)[r] of the blocked layout.
        position = jnp.argsort(perm)[:num_rows]
        block = perm.shape[0] // self.num_members
        return MemberAssignment((position // block).astype(jnp.int32))

    def _sample(self, key: Key, mean: Array, logvar: Array) -> Array:
        if self.deterministic:
            return mean
        noise = base_noise.normal(key, mean.shape, mean.dtype)
        return mean + jnp.exp(0.5 * logvar) * noise

    def step(
        self,
        key: Key,
        rollout_state: Array | MemberAssignment | None,
        states: Array,
        actions: Array,
    ) -> Array:
        """Next states ``[R, nx]`` of ``states[R, nx]`` under ``actions[R, nu]``.

        Args:
            key: randomness (TS1 permutation, aleatoric noise).
            rollout_state: for TS∞, the permutation from :meth:`init_rollout` or the
                (possibly resampled) :class:`MemberAssignment` from
                :meth:`init_step`; else None.
            states: ``[R, nx]``.
            actions: ``[R, nu]`` normalised.

        Returns:
            ``[R, nx]`` sampled (or mean) next states.
        """
        self.check_batch(states, actions)
        rows = states.shape[0]
        if self.propagation == "expectation":
            mean, _ = self.predict_all(states, actions)
            return states + mean.mean(axis=0)
        key_perm, key_noise = jax.random.split(key)
        if self.propagation == "tsinf" and isinstance(rollout_state, MemberAssignment):
            if rollout_state.members.shape != (rows,):
                raise ValueError(
                    f"tsinf needs one member per row [{rows}], got "
                    f"{tuple(rollout_state.members.shape)}"
                )
            # Every member predicts every row; each row keeps its own member's.
            mean, logvar = self.predict_all(states, actions)
            own = (rollout_state.members, jnp.arange(rows))
            return states + self._sample(key_noise, mean[own], logvar[own])
        padded = self._padded_rows(rows)
        if self.propagation == "tsinf":
            if rollout_state is None or rollout_state.shape != (padded,):
                raise ValueError(
                    f"tsinf needs the permutation [{padded}] of init_rollout, got "
                    f"{None if rollout_state is None else tuple(rollout_state.shape)}"
                )
            perm = rollout_state
        else:
            perm = base_noise.permutation(key_perm, padded)
        # Position i of the permuted batch holds row perm[i] (mod R: the padding
        # duplicates real rows); member = i // block.
        source = perm % rows
        block = padded // self.num_members
        x = self.inputs(states[source], actions[source])
        mean, logvar = self.predict_members(x.reshape(self.num_members, block, -1))
        delta = self._sample(key_noise, mean, logvar).reshape(padded, self.state_dim)
        # Scatter back to row order; padded positions (perm >= R) fall off the end.
        out = jnp.zeros((padded, self.state_dim), delta.dtype).at[perm].set(delta)
        return states + out[:rows]

    def with_propagation(
        self, propagation: str, deterministic: bool | None = None
    ) -> ProbabilisticEnsemble:
        """The same networks with another propagation (and noise setting)."""
        return dataclasses.replace(
            self,
            propagation=propagation,
            deterministic=self.deterministic
            if deterministic is None
            else deterministic,
        )

    def with_matmul_dtype(self, matmul_dtype: str) -> ProbabilisticEnsemble:
        """The same networks predicting with ``"float32"`` or ``"bfloat16"`` matmuls."""
        return dataclasses.replace(self, matmul_dtype=matmul_dtype)


def ensemble(
    *,
    key: Key,
    state_dim: int,
    action_dim: int,
    num_members: int = 5,
    hidden: Sequence[int] = (200, 200, 200, 200),
    propagation: str = "ts1",
    deterministic: bool = False,
    feature_fn: FeatureFn | None = None,
    matmul_dtype: str = "float32",
) -> ProbabilisticEnsemble:
    """A freshly initialised probabilistic ensemble (members built with filter_vmap).

    Args:
        key: initialisation randomness (one split per member).
        state_dim: nx.
        action_dim: nu.
        num_members: E >= 1 (table 4: 5).
        hidden: hidden widths (table 4: 4 x 200).
        propagation: ``"ts1"``, ``"tsinf"`` or ``"expectation"``.
        deterministic: TS1/TS∞ without aleatoric noise.
        feature_fn: per-state feature map (default identity).
        matmul_dtype: ``"float32"`` (default) or ``"bfloat16"`` for the predictions'
            matmuls (float32 accumulation; training stays float32).

    Returns:
        The ensemble, with identity normalisers until it is fitted.
    """
    if state_dim < 1 or action_dim < 1:
        raise ValueError(
            f"state_dim and action_dim must be >= 1, got {state_dim}, {action_dim}"
        )
    if num_members < 1:
        raise ValueError(f"num_members must be >= 1, got {num_members}")
    if any(int(h) < 1 for h in hidden):
        raise ValueError(f"hidden widths must be >= 1, got {tuple(hidden)}")
    if feature_fn is None:
        feature_dim = state_dim
    else:
        shape = jax.eval_shape(
            feature_fn, jax.ShapeDtypeStruct((state_dim,), jnp.float32)
        )
        feature_dim = shape.shape[-1]
    in_dim = feature_dim + action_dim
    members = eqx.filter_vmap(
        lambda k: Member(in_dim, state_dim, tuple(int(h) for h in hidden), key=k)
    )(jax.random.split(key, num_members))
    return ProbabilisticEnsemble(
        members=members,
        normalizer=Normalizer.identity(in_dim),
        output_normalizer=Normalizer.identity(state_dim),
        state_dim=state_dim,
        action_dim=action_dim,
        num_members=num_members,
        propagation=propagation,
        deterministic=deterministic,
        feature_fn=feature_fn,
        matmul_dtype=matmul_dtype,
    )
