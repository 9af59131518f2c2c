"""Machinery shared by the planners that keep weighted control sequences.

SV-MPC and SV-TrajOpt (Lambert et al. 2020, https://arxiv.org/abs/2011.07641), SMC
planning (Piché et al. 2019, https://arxiv.org/abs/1811.00353) and the Gaussian and
mixture families of VI-MPC (Okada & Taniguchi 2019, https://arxiv.org/abs/1907.04202)
all shift their sequences forward between MPC steps, check the nominal given to
``init``, resample, and read a posterior off weighted particles. Each piece is written
once here:

* :func:`roll` and :func:`shift_sequences`: drop the first steps of a sequence (or of every
  sequence in a pytree) and fill the tail, with the ``fill`` rule ``"last"`` (repeat
  the last step) or ``"init"`` (a constant);
* :func:`check_fill` and :func:`check_nominal`: the factory and ``init`` checks;
* :func:`init_opt_state` and :func:`ascent_step`: a plain or optax step of the
  particles along an ascent direction, clipped to the control box;
* :func:`resample`: multinomial or systematic ancestor indices (Douc & Cappé 2005,
  https://arxiv.org/abs/cs/0507025), also in two halves, :func:`resample_uniforms`
  (the random part) and :func:`resample_with`;
* :func:`take_rows`: the rows of every leaf of a per-row pytree (a resampled state);
* :func:`particle_posterior`: ``num`` sequences and their log-weights from weighted particles;
* :func:`uniform_log_weights`: ``log(1 / N)`` for N samples.
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp

from vimpc import optimality as opt
from vimpc.types import CONTROL_HIGH, CONTROL_LOW, Array, Key, PyTree

FILLS = ("last", "init")
RESAMPLE_METHODS = ("multinomial", "systematic")


def check_fill(fill: str) -> None:
    """Raise a ValueError unless ``fill`` is one of ``FILLS``.

    Args:
        fill: the shift fill rule of a factory.

    Raises:
        ValueError: naming the valid rules.
    """
    if fill not in FILLS:
        raise ValueError(f"fill must be one of {FILLS}, got {fill!r}")


def check_nominal(nominal: Array | None, horizon: int, action_dim: int) -> None:
    """Raise a ValueError unless ``nominal`` is None or has shape ``[H, nu]``.

    Args:
        nominal: the nominal sequence given to a planner's ``init``.
        horizon: H.
        action_dim: nu.

    Raises:
        ValueError: naming the expected and the given shape.
    """
    if nominal is not None and tuple(nominal.shape) != (horizon, action_dim):
        raise ValueError(
            f"nominal must have shape {[horizon, action_dim]}, "
            f"got shape {tuple(nominal.shape)}"
        )


def uniform_log_weights(num: int, dtype: Any) -> Array:
    """Normalised log-weights ``[num]`` of ``num`` equally weighted samples.

    Args:
        num: N >= 1.
        dtype: float dtype of the result.

    Returns:
        ``[N]`` filled with ``-log N``.
    """
    return jnp.full((num,), -math.log(num), dtype)


def roll(values: Array, num_steps: int, fill: Array | str) -> Array:
    """Roll ``values[H, ...]`` forward by ``num_steps`` and fill the tail.

    Args:
        values: the sequence, time on the leading axis.
        num_steps: steps to drop from the front (0 leaves it unchanged; more than H
            leaves only fill).
        fill: ``"last"`` repeats the last entry; an array ``[...]`` is used as is.

    Returns:
        The shifted sequence, same shape and dtype.

    Raises:
        ValueError: for a negative ``num_steps``.
    """
    horizon = values.shape[0]
    if num_steps < 0:
        raise ValueError(f"num_steps must be >= 0, got {num_steps}")
    if num_steps == 0:
        return values
    num_steps = min(num_steps, horizon)
    tail = values[-1] if isinstance(fill, str) else fill
    tail = jnp.broadcast_to(tail, (num_steps,) + values.shape[1:]).astype(values.dtype)
    return jnp.concatenate([values[num_steps:], tail], axis=0)


def shift_sequences(
    tree: PyTree,
    num_steps: int,
    fill: str,
    *,
    shape: tuple[int, ...],
    init_value: float | Array = 0.0,
) -> PyTree:
    """Roll every sequence of a pytree forward by ``num_steps`` and fill the tails.

    ``shape`` is ``[H, nu]`` or ``[K, H, nu]``. A leaf of shape ``[H, nu]`` is one
    sequence (time on axis 0) and a leaf of shape ``[K, H, nu]`` holds one sequence
    per particle (time on axis 1). Every other leaf (a step counter, weights
    ``[K]``, an optimiser's count) is returned as it is.

    Args:
        tree: the pytree, e.g. ``(particles, opt_state)``.
        num_steps: steps to drop from the front (0 returns ``tree`` itself).
        fill: ``"last"`` repeats each sequence's last step, ``"init"`` fills with
            ``init_value``.
        shape: ``[H, nu]``, or ``[K, H, nu]`` for per-particle sequences.
        init_value: the fill of ``"init"``, a scalar or ``[nu]``.

    Returns:
        The shifted pytree, same structure, shapes and dtypes.

    Raises:
        ValueError: for a negative ``num_steps`` or an unknown ``fill``.
    """
    if num_steps < 0:
        raise ValueError(f"num_steps must be >= 0, got {num_steps}")
    check_fill(fill)
    if num_steps == 0:
        return tree
    shape = tuple(shape)
    tail = "last" if fill == "last" else jnp.full(shape[-1:], init_value)

    def leaf(x):
        leaf_shape = getattr(x, "shape", None)
        if leaf_shape == shape[-2:]:
            return roll(x, num_steps, tail)
        if leaf_shape == shape:
            return jax.vmap(lambda seq: roll(seq, num_steps, tail))(x)
        return x

    return jax.tree.map(leaf, tree)


def init_opt_state(optimizer: Any, particles: Array) -> PyTree:
    """The optax state of ``optimizer`` for ``particles``, ``()`` without one.

    Args:
        optimizer: an optax ``GradientTransformation`` or None.
        particles: ``[K, H, nu]`` the parameters it will update.

    Returns:
        ``optimizer.init(particles)``, or ``()`` when ``optimizer`` is None.
    """
    return () if optimizer is None else optimizer.init(particles)


def ascent_step(
    particles: Array,
    direction: Array,
    opt_state: PyTree,
    *,
    optimizer: Any,
    step_size: float,
) -> tuple[Array, PyTree]:
    """Move the particles along an ascent direction and clip them to the box.

    Without an optimiser this is the step of eq. (15) of Lambert et al. 2020,
    ``theta + epsilon phi``; an optax optimiser minimises, so it is given ``-phi``.

    Args:
        particles: ``[K, H, nu]`` current particles.
        direction: ``[K, H, nu]`` ascent direction ``phi`` (e.g. the SVGD direction).
        opt_state: the optax state from :func:`init_opt_state` (``()`` without one).
        optimizer: an optax ``GradientTransformation``, or None for the plain step.
        step_size: epsilon > 0 of the plain step (unused with an optimiser).

    Returns:
        ``(particles[K, H, nu], opt_state)``, the particles within ``[-1, 1]``.
    """
    if optimizer is None:
        delta = step_size * direction
    else:
        # optax (e.g. Adam's bias correction) relies on standard promotion.
        with jax.numpy_dtype_promotion("standard"):
            delta, opt_state = optimizer.update(-direction, opt_state, particles)
    return jnp.clip(particles + delta, CONTROL_LOW, CONTROL_HIGH), opt_state


def resample_uniforms(
    key: Key, num: int, method: str = "multinomial", dtype: Any = jnp.float32
) -> Array:
    """The uniform numbers that :func:`resample` draws, before it sees the weights.

    They depend on the key only, so a sweep can draw every depth's uniforms before
    it runs and pass them to :func:`resample_with`.

    Args:
        key: randomness.
        num: how many indices will be drawn.
        method: ``"multinomial"`` or ``"systematic"``.
        dtype: float dtype of the weights.

    Returns:
        ``[num]`` i.i.d. positions for ``"multinomial"``; ``[]`` the offset ``u``
        of the positions ``(i + u) / num`` for ``"systematic"``.

    Raises:
        ValueError: for an unknown method.
    """
    if method not in RESAMPLE_METHODS:
        raise ValueError(
            f"resampling method must be one of {RESAMPLE_METHODS}, got {method!r}"
        )
    if method == "multinomial":
        # i.i.d. inverse-CDF draws: O(N log N), where Gumbel-max categorical
        # sampling would draw N x N noise.
        return jax.random.uniform(key, (num,), dtype)
    return jax.random.uniform(key, (), dtype)


def _systematic_positions(index: Array, offset: Array, num: int) -> Array:
    return (index.astype(offset.dtype) + offset) / num


#: Lengths from which :func:`prefix_sum` uses blocked matrix products.
_BLOCKED_PREFIX_MIN = 64
_BLOCKED_PREFIX_MAX = 1 << 16


def prefix_sum(values: Array) -> Array:
    """``jnp.cumsum(values)`` of a float vector ``[N]``, to within rounding.

    For ``64 <= N <= 65536`` the vector is cut into ``B`` blocks of ``b ~ sqrt(N)``
    and summed by two small products with triangular matrices of ones (within each
    block, then the blocks' totals), at full float32 precision: about ``2 N^1.5``
    multiply-adds in two matrix products, where XLA CPU lowers ``jnp.cumsum`` as an
    associative scan of ``2 log2 N`` rounds of small kernels (three times slower at
    N = 1500, docs/speed.md). The sums of non-negative values are added in another
    order than ``jnp.cumsum``'s, so they may differ from it in the last bits;
    integer-valued sums below 2**24 are exact either way.
    """
    num = values.shape[0]
    if values.ndim != 1 or not _BLOCKED_PREFIX_MIN <= num <= _BLOCKED_PREFIX_MAX:
        return jnp.cumsum(values, axis=0)
    block = math.isqrt(num - 1) + 1
    blocks = -(-num // block)
    rows = jnp.pad(values, (0, blocks * block - num)).reshape(blocks, block)
    dtype = values.dtype
    highest = jax.lax.Precision.HIGHEST
    within = jnp.matmul(
        rows, jnp.triu(jnp.ones((block, block), dtype)), precision=highest
    )
    before = jnp.matmul(
        jnp.tril(jnp.ones((blocks, blocks), dtype), -1),
        within[:, -1],
        precision=highest,
    )
    return (within + before[:, None]).reshape(-1)[:num]


def _systematic_counts(cdf: Array, offset: Array, num: int) -> Array:
    """``searchsorted(cdf, (arange(num) + offset) / num, side="right")`` in O(N).

    The positions ``p_i`` are sorted, so ``cdf_k <= p_i`` holds exactly for
    ``i >= j_k``, the first position at or above ``cdf_k``; the result is the
    running count of the ``j_k``. Each ``j_k`` starts from the estimate
    ``ceil(num cdf_k - offset)``, off by at most one in float32, and is corrected
    with the same comparisons against the positions as the binary search makes.
    """
    last = jnp.asarray(num, jnp.int32)
    j = jnp.ceil(cdf * num - offset)
    j = jnp.clip(jnp.where(jnp.isfinite(j), j, num), 0, num).astype(jnp.int32)
    for _ in range(2):
        below = _systematic_positions(j - 1, offset, num) >= cdf
        j = jnp.where((j > 0) & below, j - 1, j)
    for _ in range(2):
        above = _systematic_positions(j, offset, num) < cdf
        j = jnp.where((j < last) & above, j + 1, j)
    counts = jnp.zeros((num + 1,), jnp.float32).at[j].add(1.0)
    # Integers below 2**24: the float32 running sum is exact.
    return jnp.round(prefix_sum(counts[:num])).astype(jnp.int32)


def resample_with(
    log_weights: Array, uniforms: Array, method: str = "multinomial"
) -> Array:
    """Indices drawn in proportion to the weights at given uniforms.

    Args:
        log_weights: ``[N]`` log-weights (need not be normalised; ``-inf`` allowed:
            such an index is never drawn unless all are ``-inf``, which counts as
            uniform).
        uniforms: from :func:`resample_uniforms` with the same ``method``.
        method: ``"multinomial"`` or ``"systematic"``.

    Returns:
        ``[num]`` int32 indices into ``log_weights`` (``num = N`` for systematic).
    """
    log_weights = opt.normalize(log_weights)
    cdf = prefix_sum(jnp.exp(log_weights))
    # Rounding can leave cdf[-1] a little below 1; pin it so that no index falls off
    # the end.
    cdf = cdf.at[-1].set(jnp.inf)
    if method == "systematic":
        # Sorted positions: a linear pass instead of a binary search, which XLA
        # CPU runs as log2(N) rounds of small kernels (docs/speed.md).
        return _systematic_counts(cdf, uniforms, log_weights.shape[0])
    return jnp.searchsorted(cdf, uniforms, side="right").astype(jnp.int32)


def resample(
    key: Key,
    log_weights: Array,
    method: str = "multinomial",
    num: int | None = None,
) -> Array:
    """Indices ``[num]`` drawn in proportion to the weights.

    Both methods invert the weights' CDF: ``"multinomial"`` at ``num`` independent
    uniform positions (N i.i.d. categorical draws, Piché et al. 2019 alg. 1 line 10),
    ``"systematic"`` at the stratified positions ``(i + u) / num`` with one uniform
    offset ``u``, so that index ``k`` appears ``floor(num w_k)`` or
    ``ceil(num w_k)`` times (lower variance; the identity for uniform weights and
    ``num = N``).

    Args:
        key: randomness.
        log_weights: ``[N]`` log-weights (need not be normalised; ``-inf`` allowed:
            such an index is never drawn unless all are ``-inf``, which counts as
            uniform).
        method: ``"multinomial"`` or ``"systematic"``.
        num: how many indices to draw (default N).

    Returns:
        ``[num]`` int32 indices into ``log_weights``.

    Raises:
        ValueError: for an unknown method.
    """
    num = log_weights.shape[0] if num is None else num
    uniforms = resample_uniforms(key, num, method, log_weights.dtype)
    if method == "systematic" and num != log_weights.shape[0]:
        positions = _systematic_positions(jnp.arange(num), uniforms, num)
        return resample_with(log_weights, positions, "multinomial")
    return resample_with(log_weights, uniforms, method)


def take_rows(tree: PyTree, index: Array) -> PyTree:
    """The rows ``index`` of every leaf of a per-row pytree (leading axis = row).

    Args:
        tree: a pytree whose every leaf has the rows on its leading axis (None: no
            leaves).
        index: ``[R']`` int row indices, e.g. ancestors from :func:`resample`.

    Returns:
        The same structure with leaves ``x[index]``.
    """
    return jax.tree.map(lambda x: x[index], tree)


def particle_posterior(
    key: Key,
    particles: Array,
    log_weights: Array,
    num: int,
    *,
    by_weight: bool = False,
    noise_std: float | None = None,
) -> tuple[Array, Array]:
    """``num`` control sequences and their normalised log-weights from particles.

    With ``by_weight=False`` (Stein particles) row ``i`` is particle ``i mod K``, so
    every particle appears, and a particle's weight is shared equally among its
    copies. ``noise_std`` then perturbs the rows after the first K by the particles'
    Gaussian policies, ``N(theta, noise_std^2 I)``, clipped to the control box. With
    ``by_weight=True`` (SMC) the rows are drawn by weight and weigh ``1 / num`` each.

    Args:
        key: randomness of the noise or the draw (unused by an exact enumeration).
        particles: ``[K, H, nu]``.
        log_weights: ``[K]`` normalised log particle weights.
        num: rows to return.
        by_weight: draw the rows from the weights instead of enumerating particles.
        noise_std: std of the policy noise of the enumerated rows (None: none).

    Returns:
        ``(controls[num, H, nu], log_weights[num])``.
    """
    if by_weight:
        index = jax.random.categorical(key, log_weights, shape=(num,))
        controls = particles[index]
        return controls, uniform_log_weights(num, controls.dtype)
    num_particles = particles.shape[0]
    index = jnp.arange(num) % num_particles
    controls = particles[index]
    if noise_std is not None:
        # The first K rows are the particles themselves.
        noise = jax.random.normal(key, controls.shape, controls.dtype)
        noise = jnp.where((jnp.arange(num) < num_particles)[:, None, None], 0.0, noise)
        controls = jnp.clip(controls + noise_std * noise, CONTROL_LOW, CONTROL_HIGH)
    copies = jnp.bincount(index, length=num_particles)
    with jax.numpy_dtype_promotion("standard"):
        log_w = log_weights[index] - jnp.log(copies[index].astype(controls.dtype))
    return controls, opt.normalize(log_w)


def particle_components(particles: Array, log_weights: Array) -> tuple[Array, Array]:
    """The components of a particle posterior: ``(particles[K, H, nu], weights[K])``.

    The particles are clipped to the control box (what would be executed) and the
    weights are ``exp(log_weights)`` renormalised in log space (float32 log-weights of
    large costs lose digits, so they sum to 1 only to about 1e-5); this is
    :attr:`vimpc.types.Planner.components` of the particle planners.
    """
    weights = jnp.exp(opt.normalize(log_weights))
    return jnp.clip(particles, CONTROL_LOW, CONTROL_HIGH), weights
