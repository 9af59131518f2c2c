"""Base noise of the planners: standard normals from a counter-based generator.

Every sampling planner first draws standard-normal base noise ``[N, H, nu]`` from a
key and only then transforms it (STYLE.md section 4). This module draws that noise
with one of three generators:

* ``"threefry"``: the numbers of :func:`jax.random.normal`, bit for bit: JAX's
  Threefry-2x32 (20 rounds; Salmon et al., below) with the inverse-error-function
  transform. On the CPU JAX lowers Threefry as a loop of five
  trips over the whole array; here the 20 rounds are written out in ``jax.numpy``
  (:func:`threefry2x32`), so that the bits and the transform fuse into one
  vectorised pass over the flat array, stored once and then reshaped (fused into
  its consumers instead, XLA CPU recomputed it for each of them and vectorised it
  along a 2-wide minor axis; docs/speed.md). :func:`uniform` and
  :func:`truncated_normal` give :mod:`jax.random`'s numbers the same way.
  Where this path does not apply (a key of another PRNG implementation, a dtype
  other than float32, ``jax_threefry_partitionable`` off, 2**32 numbers or more)
  :func:`jax.random.normal` itself is called.
* ``"philox"``: Philox-4x32-10 (Salmon, Moraes, Dror and Shaw, *Parallel random
  numbers: as easy as 1, 2, 3*, SC 2011, https://doi.org/10.1145/2063384.2063405),
  written in ``jax.numpy``, each 32-bit word turned into one normal by the inverse
  error function. Philox-4x32-10 passes TestU01's BigCrush (ibid., table 2); the
  test suite checks moments, correlations and chi-square tests of the normals and
  of the raw words.
* ``"fast"`` (the default): Threefry-2x32 with 20 rounds (as above: the variant
  Salmon et al. recommend and :mod:`jax.random` uses, which passes BigCrush) of the
  counters ``(0, b)``, **both** output words of each block used (a draw of ``n``
  numbers needs ``n / 2`` blocks instead of ``n``), each word turned into one normal
  as for Philox but through the single-precision inverse error function of Giles
  (*Approximating the erfinv function*, GPU Computing Gems Jade Edition, 2011; one
  logarithm and one polynomial; relative error below 1e-6 against the normal
  quantile, tested) instead of :func:`jax.lax.erf_inv` (whose ``log1p`` costs
  more). Faster than ``"threefry"`` on the CPU, which it replaced as the default
  (docs/speed.md); different numbers from :func:`jax.random.normal`.

All three are pure functions of ``(key, shape, dtype)``: the same under ``jit``,
``vmap`` (over keys) and ``lax.scan``. The Philox key is the key's data (two 32-bit
words; longer keys are folded to two by XOR); the counter of block ``b`` is
``(b, 0, 0, 0)``; for ``B`` blocks the output is word 0 of blocks ``0..B-1``, then
word 1, word 2 and word 3, cut to the size; ``"fast"`` lays out its two words the
same way. The generators give different numbers for the same key.

The generator used when a planner does not name one is :func:`default_generator`:
the environment variable ``VIMPC_NOISE_GENERATOR`` where it is set, else
``DEFAULT_GENERATOR``; :func:`use_generator` changes it for a block of code (it is
read when a planner's step is traced, so set it before the first ``jit`` call).
docs/speed.md has the measured speed of all three.

:func:`permutation` is a uniformly random permutation for the ensemble's row
assignment (PETS's TS1), from single-operand sorts of packed 32-bit keys rather than
:func:`jax.random.permutation`'s sorts of a key with a second operand (about four
times faster on the CPU; docs/speed.md).
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
from collections.abc import Iterator, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from vimpc.types import Array, Key

GENERATORS = ("fast", "threefry", "philox")
#: The generator of planners that name none (docs/speed.md: the fastest here).
DEFAULT_GENERATOR = "fast"
ENV_VAR = "VIMPC_NOISE_GENERATOR"

# Threefry-2x32 rotation constants of the two alternating groups of four rounds and
# its key-schedule parity (Salmon et al. 2011, table 4; as in jax.random).
_THREEFRY_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
_THREEFRY_PARITY = 0x1BD11BDA
_THREEFRY = "threefry2x32"  # the name of JAX's default PRNG implementation

# Philox-4x32 multipliers and Weyl key increments (Salmon et al. 2011, sec. 5.1).
_M0 = 0xD2511F53
_M1 = 0xCD9E8D57
_W0 = 0x9E3779B9
_W1 = 0xBB67AE85
_ROUNDS = 10
_MASK16 = 0xFFFF

_override: list[str] = []


def check_generator(name: str) -> str:
    """``name`` if it is a generator, else a ValueError naming it and the valid ones."""
    if name not in GENERATORS:
        raise ValueError(
            f"unknown noise generator {name!r}; valid: {', '.join(GENERATORS)}"
        )
    return name


def default_generator() -> str:
    """The generator used where none is named (see the module docstring)."""
    if _override:
        return _override[-1]
    env = os.environ.get(ENV_VAR)
    if env:
        try:
            return check_generator(env.strip())
        except ValueError as err:
            raise ValueError(f"{ENV_VAR}: {err}") from None
    return DEFAULT_GENERATOR


@contextlib.contextmanager
def use_generator(name: str) -> Iterator[None]:
    """Within the block, planners that name no generator trace with ``name``."""
    _override.append(check_generator(name))
    try:
        yield
    finally:
        _override.pop()


def _key_words(key: Key) -> tuple[Array, Array]:
    """Two uint32 words from a typed or a raw ``uint32[2]`` key."""
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        data = jax.random.key_data(key)
    else:
        data = jnp.asarray(key)
    data = data.astype(jnp.uint32).reshape(-1)
    k0, k1 = data[0], data[1]
    for i in range(2, data.shape[0]):  # e.g. rbg keys: fold 4 words into 2
        if i % 2 == 0:
            k0 = k0 ^ data[i]
        else:
            k1 = k1 ^ data[i]
    return k0, k1


def _mulhilo(a: Array, m: int) -> tuple[Array, Array]:
    """High and low 32 bits of ``a * m`` (uint32 ``a``, constant ``m``).

    Without 64-bit integers (x64 off) the high word is built from 16-bit halves
    (Warren, *Hacker's Delight*, 2nd ed., sec. 8-2, ``mulhu``).
    """
    lo = a * jnp.uint32(m)
    a_lo = a & jnp.uint32(_MASK16)
    a_hi = a >> jnp.uint32(16)
    m_lo = jnp.uint32(m & _MASK16)
    m_hi = jnp.uint32(m >> 16)
    t = a_lo * m_lo
    u = a_hi * m_lo + (t >> jnp.uint32(16))
    v = a_lo * m_hi + (u & jnp.uint32(_MASK16))
    hi = a_hi * m_hi + (u >> jnp.uint32(16)) + (v >> jnp.uint32(16))
    return hi, lo


def philox4x32(counters: Sequence[Array], key: tuple[Array, Array]) -> list[Array]:
    """Philox-4x32-10 of the four uint32 counter words under a two-word key.

    Args:
        counters: four uint32 arrays of one shape (words 0..3 of each block).
        key: two uint32 scalars (or arrays that broadcast with the counters).

    Returns:
        The four output words, uint32 arrays of the counters' shape.
    """
    c0, c1, c2, c3 = (jnp.asarray(c, jnp.uint32) for c in counters)
    k0, k1 = (jnp.asarray(k, jnp.uint32) for k in key)
    for round_ in range(_ROUNDS):
        if round_ > 0:
            k0 = k0 + jnp.uint32(_W0)
            k1 = k1 + jnp.uint32(_W1)
        hi0, lo0 = _mulhilo(c0, _M0)
        hi1, lo1 = _mulhilo(c2, _M1)
        c0, c1, c2, c3 = hi1 ^ c1 ^ k0, lo1, hi0 ^ c3 ^ k1, lo0
    return [c0, c1, c2, c3]


def _rotate_left(x: Array, r: int) -> Array:
    return (x << jnp.uint32(r)) | (x >> jnp.uint32(32 - r))


def threefry2x32(
    key: tuple[Array, Array], counters: tuple[Array, Array]
) -> tuple[Array, Array]:
    """Threefry-2x32 (20 rounds) of two uint32 counter words, unrolled.

    The same function as JAX's ``threefry2x32`` primitive, written out round by
    round so that XLA fuses it into its consumers.

    Args:
        key: two uint32 scalars (or arrays that broadcast with the counters).
        counters: two uint32 arrays of one shape.

    Returns:
        The two output words, uint32 arrays of the counters' shape.
    """
    k0, k1 = (jnp.asarray(k, jnp.uint32) for k in key)
    schedule = (k0, k1, k0 ^ k1 ^ jnp.uint32(_THREEFRY_PARITY))
    x0 = jnp.asarray(counters[0], jnp.uint32) + schedule[0]
    x1 = jnp.asarray(counters[1], jnp.uint32) + schedule[1]
    for group in range(5):
        for r in _THREEFRY_ROTATIONS[group % 2]:
            x0 = x0 + x1
            x1 = x0 ^ _rotate_left(x1, r)
        x0 = x0 + schedule[(group + 1) % 3]
        x1 = x1 + schedule[(group + 2) % 3] + jnp.uint32(group + 1)
    return x0, x1


def _unrolled_threefry_key(key: Key) -> bool:
    """Whether ``key`` is one whose jax.random numbers the unrolled Threefry gives."""
    if not getattr(jax.config, "jax_threefry_partitionable", False):
        return False
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return key.shape == () and str(jax.random.key_impl(key)) == _THREEFRY
    return key.shape == (2,) and str(jax.config.jax_default_prng_impl) == _THREEFRY


def _counter_words(key: Key, size: int) -> tuple[Array, Array]:
    """The two output words of the 64-bit counters ``0..size-1`` (high word 0)."""
    return _threefry_words(jax.lax.iota(jnp.uint32, size), _key_words(key))


def _once(fn, word: Array, like):
    """``fn()`` computed in one trip of a loop whose trip count XLA cannot fold.

    The loop makes XLA store the result: the fused, vectorised computation of
    ``fn`` runs once in the loop body, and every consumer reads the stored arrays.
    Fused into its consumers instead, XLA CPU recomputes it for each of them,
    element by element (50-100x slower for Philox's four words, docs/speed.md); an
    optimization barrier does not help there, the CPU pipeline removes it before
    fusion.

    Args:
        fn: ``() -> pytree`` of arrays.
        word: any traced uint32 scalar (a key word), so that the trip count is
            not a constant.
        like: the pytree of :class:`jax.ShapeDtypeStruct` that ``fn`` returns.
    """
    trips = jnp.minimum(word, jnp.uint32(1)) | jnp.uint32(1)
    zeros = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), like)
    _, out = jax.lax.while_loop(
        lambda carry: carry[0] < trips,
        lambda carry: (carry[0] + jnp.uint32(1), fn()),
        (jnp.uint32(0), zeros),
    )
    return out


def _unrolled(key: Key, shape: tuple[int, ...], dtype) -> bool:
    """Whether the unrolled Threefry gives ``jax.random``'s numbers of this call."""
    size = math.prod(shape)
    return (
        jnp.dtype(dtype) == jnp.float32
        and 0 < size < 2**32
        and _unrolled_threefry_key(key)
    )


def _threefry_unit(key: Key, shape: tuple[int, ...]) -> Array:
    """``jax.random.uniform(key, shape)`` before its scaling: floats in [0, 1)."""
    # The partitionable layout of jax.random.bits: element i has the 64-bit counter
    # i, and its 32 bits are the XOR of the two outputs.
    out0, out1 = _counter_words(key, math.prod(shape))
    words = out0 ^ out1
    # 23 mantissa bits under the exponent of 1.0, minus 1.
    mantissa = (words >> jnp.uint32(9)) | jnp.uint32(0x3F800000)
    return jax.lax.bitcast_convert_type(mantissa, jnp.float32) - jnp.float32(1.0)


def _random_bits(key: Key, shape: tuple[int, ...]) -> Array:
    """``jax.random.bits(key, shape, uint32)``, bit for bit, computed and stored once.

    The unrolled Threefry for the keys :func:`normal` unrolls; any other key goes to
    :func:`jax.random.bits` itself.
    """
    size = math.prod(shape)
    if not (0 < size < 2**32 and _unrolled_threefry_key(key)):
        return jax.random.bits(key, shape, jnp.uint32)

    def draw():
        out0, out1 = _counter_words(key, size)
        return out0 ^ out1

    flat = jax.ShapeDtypeStruct((size,), jnp.uint32)
    return _once(draw, _key_words(key)[0], flat).reshape(shape)


@functools.partial(jax.jit, static_argnums=(1, 2))
def _threefry_normal(key: Key, shape: tuple[int, ...], dtype) -> Array:
    """``jax.random.normal(key, shape, dtype)``, with the Threefry rounds unrolled."""
    if not _unrolled(key, shape, dtype):
        return jax.random.normal(key, shape, dtype)
    # jax.random.uniform on [nextafter(-1, 0), 1), then the inverse error function
    # (jax.random.normal).
    one = jnp.float32(1.0)
    low_end = np.nextafter(np.float32(-1.0), np.float32(0.0))

    # Element-wise on the flat vector, reshaped last: XLA CPU vectorises a fused
    # loop along the minor axis, which for [N, H, 2] has 2 elements (up to 4x
    # slower, docs/speed.md).
    def draw():
        floats = _threefry_unit(key, shape)
        u = jax.lax.max(jnp.float32(low_end), floats * (one - low_end) + low_end)
        return jnp.float32(math.sqrt(2.0)) * jax.lax.erf_inv(u)

    flat = jax.ShapeDtypeStruct((math.prod(shape),), jnp.float32)
    return _once(draw, _key_words(key)[0], flat).reshape(shape)


def uniform(
    key: Key, shape: Sequence[int], dtype=jnp.float32, minval=0.0, maxval=1.0
) -> Array:
    """``jax.random.uniform(key, shape, dtype, minval, maxval)``, bit for bit.

    For the keys :func:`normal` unrolls the Threefry rounds are written out and
    computed in one vectorised pass, stored once (on XLA CPU about twice as fast
    as ``jax.random.uniform``'s loop); any other key, dtype or size goes to
    :func:`jax.random.uniform` itself. ``minval`` and ``maxval`` broadcast against
    ``shape`` as there.
    """
    shape = tuple(int(s) for s in shape)
    return _uniform(key, shape, jnp.dtype(dtype), minval, maxval)


@functools.partial(jax.jit, static_argnums=(1, 2))
def _uniform(key: Key, shape: tuple[int, ...], dtype, minval, maxval) -> Array:
    if not _unrolled(key, shape, dtype):
        return jax.random.uniform(key, shape, dtype, minval, maxval)
    # Flat, as in _threefry_normal; the range is broadcast to the shape, then flat.
    minval = jnp.broadcast_to(jnp.asarray(minval, dtype), shape).reshape(-1)
    maxval = jnp.broadcast_to(jnp.asarray(maxval, dtype), shape).reshape(-1)

    def draw():
        floats = _threefry_unit(key, shape)
        return jax.lax.max(minval, floats * (maxval - minval) + minval)

    # Computed once and stored: fused into each of several consumers (an inverse
    # error function that XLA splits into its two branches, a comparison and a
    # select), the 20 rounds would be recomputed by every one of them.
    flat = jax.ShapeDtypeStruct((math.prod(shape),), dtype)
    return _once(draw, _key_words(key)[0], flat).reshape(shape)


def truncated_normal(
    key: Key, lower: Array, upper: Array, shape: Sequence[int], dtype=jnp.float32
) -> Array:
    """``jax.random.truncated_normal(key, lower, upper, shape, dtype)``, bit for bit.

    The inverse-CDF draw ``sqrt(2) erfinv(u)``, ``u`` uniform between
    ``erf(lower / sqrt 2)`` and ``erf(upper / sqrt 2)`` (:func:`uniform`), clipped
    to the open interval as there. ``lower`` and ``upper`` broadcast against
    ``shape``; their ``erf`` and open bounds are computed at their own shape (e.g.
    ``[nu]`` for ``[N, nu]`` draws) and then broadcast.
    """
    shape = tuple(int(s) for s in shape)
    sqrt2 = np.array(np.sqrt(2), jnp.dtype(dtype))
    lower = jnp.asarray(lower, dtype)
    upper = jnp.asarray(upper, dtype)
    u = uniform(
        key, shape, dtype, jax.lax.erf(lower / sqrt2), jax.lax.erf(upper / sqrt2)
    )
    inf = jnp.asarray(np.inf, dtype)
    return jnp.clip(
        sqrt2 * jax.lax.erf_inv(u),
        jnp.broadcast_to(jax.lax.nextafter(lower, inf), shape),
        jnp.broadcast_to(jax.lax.nextafter(upper, -inf), shape),
    )


def split(key: Key, num: int = 2) -> Key:
    """``jax.random.split(key, num)``, bit for bit, with the Threefry rounds unrolled.

    For the keys :func:`normal` unrolls (a Threefry key, the partitionable layout);
    any other key goes to :func:`jax.random.split` itself.
    """
    return _split(key, int(num))


@functools.partial(jax.jit, static_argnums=(1,))
def _split(key: Key, num: int) -> Key:
    if num >= 2**32 or not _unrolled_threefry_key(key):
        return jax.random.split(key, num)
    # jax.random.split of a Threefry key in the partitionable layout: new key i is
    # the two output words of the 64-bit counter i.
    data = jnp.stack(_counter_words(key, num), axis=-1)
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.wrap_key_data(data, impl=jax.random.key_impl(key))
    return data


def bits(key: Key, num_blocks: int) -> list[Array]:
    """The four ``uint32[num_blocks]`` Philox output words of blocks ``0..num_blocks-1``."""
    if num_blocks >= 2**32:
        raise ValueError(f"at most 2**32 - 1 blocks per key, got {num_blocks}")
    return _bits(key, num_blocks)


@functools.partial(jax.jit, static_argnums=(1,))
def _bits(key: Key, num_blocks: int) -> list[Array]:
    return _philox_words(jnp.arange(num_blocks, dtype=jnp.uint32), _key_words(key))


def _word_normals(word: Array, dtype, fast: bool = False) -> Array:
    """Standard normals from uint32 words: ``sqrt(2) erfinv(u)``, ``u`` on 2**24 points.

    ``u = (k + 1/2) 2**-23 - 1`` for the top 24 bits ``k``: symmetric about 0 and
    inside the open interval (-1, 1), so every value is finite (at most 5.4 sd).
    ``fast``: :func:`erfinv_float32` for float32 (the ``"fast"`` generator).
    """
    top = (word >> jnp.uint32(8)).astype(jnp.int32).astype(dtype)
    u = (top + 0.5) * jnp.asarray(2.0**-23, dtype) - 1
    inverse = erfinv_float32 if fast and dtype == jnp.float32 else jax.lax.erf_inv
    return jnp.asarray(math.sqrt(2.0), dtype) * inverse(u)


# Giles (2011), the single-precision erfinv: coefficients of p(w) for
# w = -log((1 - x)(1 + x)) < 5 (about |erfinv(x)| < 2.2) on w - 2.5, else on
# sqrt(w) - 3; highest degree first.
_ERFINV_CENTRAL = (
    2.81022636e-08, 3.43273939e-07, -3.5233877e-06, -4.39150654e-06,
    0.00021858087, -0.00125372503, -0.00417768164, 0.246640727, 1.50140941,
)  # fmt: skip
_ERFINV_TAIL = (
    -0.000200214257, 0.000100950558, 0.00134934322, -0.00367342844,
    0.00573950773, -0.0076224613, 0.00943887047, 1.00167406, 2.83297682,
)  # fmt: skip


def erfinv_float32(x: Array) -> Array:
    """The inverse error function of float32 ``x`` in ``(-1, 1)`` (Giles 2011).

    One logarithm of ``(1 - x)(1 + x)`` and one polynomial whose coefficients are
    selected per element (the central or the tail branch), so a SIMD lane computes
    one branch. Relative error below 1e-6 (tests/test_noise.py); ``+-1`` and
    beyond are not handled (the generators never produce them).
    """
    x = jnp.asarray(x, jnp.float32)
    w = -jnp.log((1.0 - x) * (1.0 + x))
    central = w < 5.0
    w = jnp.where(central, w - 2.5, jnp.sqrt(w) - 3.0)
    p = jnp.where(central, _ERFINV_CENTRAL[0], _ERFINV_TAIL[0])
    for a, b in zip(_ERFINV_CENTRAL[1:], _ERFINV_TAIL[1:], strict=True):
        p = jnp.where(central, a, b) + p * w
    return p * x


def _philox_words(block: Array, key: tuple[Array, Array]) -> list[Array]:
    zero = jnp.zeros((), jnp.uint32)
    return philox4x32((block, zero, zero, zero), key)


def _threefry_words(block: Array, key: tuple[Array, Array]) -> tuple[Array, Array]:
    return threefry2x32(key, (jnp.zeros_like(block), block))


def _block_normals(key: Key, shape, dtype, *, width: int, words_of, fast: bool):
    """Normals of ``shape`` from the ``width`` words of blocks ``0..B-1``.

    Word 0 of every block, then word 1, ..., cut to the size: the layout of
    ``"philox"`` and ``"fast"``.
    """
    size = math.prod(shape)
    if size == 0:
        return jnp.zeros(shape, dtype)
    num_blocks = -(-size // width)
    if num_blocks >= 2**32:
        raise ValueError(f"at most 2**32 - 1 blocks per key, got {num_blocks}")
    compute = jnp.float32 if jnp.finfo(dtype).bits < 32 else dtype
    k0, k1 = _key_words(key)

    def draw():
        block = jax.lax.iota(jnp.uint32, num_blocks)
        words = words_of(block, (k0, k1))
        return tuple(_word_normals(w, compute, fast) for w in words)

    like = (jax.ShapeDtypeStruct((num_blocks,), compute),) * width
    outs = _once(draw, k0, like)
    return jnp.concatenate(outs)[:size].reshape(shape).astype(dtype)


# Jitted as jax.random's samplers are: called outside a jit (a planner's init), the
# hundreds of element-wise operations would otherwise each be dispatched on their own.
@functools.partial(jax.jit, static_argnums=(1, 2))
def _philox_normal(key: Key, shape: tuple[int, ...], dtype) -> Array:
    return _block_normals(
        key, shape, dtype, width=4, words_of=_philox_words, fast=False
    )


@functools.partial(jax.jit, static_argnums=(1, 2))
def _fast_normal(key: Key, shape: tuple[int, ...], dtype) -> Array:
    return _block_normals(
        key, shape, dtype, width=2, words_of=_threefry_words, fast=True
    )


def normal(
    key: Key,
    shape: Sequence[int],
    dtype=jnp.float32,
    *,
    generator: str | None = None,
) -> Array:
    """Standard-normal noise of ``shape`` from ``key``.

    Args:
        key: a typed key (``jax.random.key``) or a raw ``uint32[2]`` key.
        shape: the output shape.
        dtype: a float dtype.
        generator: ``"fast"``, ``"threefry"`` or ``"philox"``; None:
            :func:`default_generator`.

    Returns:
        ``dtype[shape]`` standard normals.
    """
    name = default_generator() if generator is None else check_generator(generator)
    shape = tuple(int(s) for s in shape)
    if name == "fast":
        return _fast_normal(key, shape, jnp.dtype(dtype))
    if name == "threefry":
        return _threefry_normal(key, shape, jnp.dtype(dtype))
    return _philox_normal(key, shape, jnp.dtype(dtype))


#: :func:`permutation`'s collision rule, as :func:`jax.random.permutation`'s: rounds
#: enough that the random key of ``k`` rounds has at least ``n**3`` values.
_PERMUTATION_EXPONENT = 3
#: Above this size the packed keys would keep too few random bits per round.
_PACKED_PERMUTATION_MAX = 2**24


def permutation_rounds(n: int, random_bits: int | None = None) -> tuple[int, int]:
    """``(rounds, random_bits)`` of :func:`permutation` for ``n`` elements.

    ``random_bits`` defaults to all ``32 - b`` bits above the ``b`` position bits;
    the rounds are the fewest whose random bits together reach ``3 log2 n``.
    """
    n = int(n)
    most = 32 - max(1, (n - 1).bit_length())
    if random_bits is None:
        random_bits = most
    elif not 1 <= random_bits <= most:
        raise ValueError(
            f"random_bits must be in 1..{most} for n = {n}, got {random_bits}"
        )
    needed = _PERMUTATION_EXPONENT * math.log2(max(n, 2))
    return max(1, math.ceil(needed / random_bits)), random_bits


def permutation(key: Key, n: int, *, random_bits: int | None = None) -> Array:
    """A uniformly random permutation ``int32[n]`` of ``0..n-1`` from ``key``.

    Each round draws 32 random bits per position, keeps the top ``32 - b`` of them
    (``b`` bits hold a position ``< n``), puts the position in the low ``b`` bits and
    sorts these keys: one single-operand sort, whose low bits say which position
    moves where. Round ``k`` reorders the result of round ``k - 1``, so ties of the
    random bits keep the previous round's order; the ``k`` rounds together sort by
    one random key of ``k (32 - b)`` bits (the last round's the most significant),
    ties broken by the original order. The result is exactly uniform unless two
    elements tie in every round, which has probability at most ``n (n - 1) / 2 /
    2**(k (32 - b))``; the rounds follow :func:`jax.random.permutation`'s rule (a
    key of at least ``n**3`` values, :func:`permutation_rounds`), so this bound is
    at most ``1 / (2 n)``, and far less for most ``n`` (``2.8e-9`` at 10 000).
    Round ``k`` uses row ``k`` of ``jax.random.bits(key, (rounds, n), uint32)`` (its
    numbers, with the Threefry rounds unrolled).
    Beyond ``2**24`` elements :func:`jax.random.permutation` is called. The numbers
    differ from :func:`jax.random.permutation`'s for the same key.

    Args:
        key: a typed or raw key.
        n: the number of elements.
        random_bits: random bits kept per round, just above the position bits
            (tests; default all ``32 - b``).

    Returns:
        ``int32[n]``: position ``i`` holds element ``perm[i]``.
    """
    n = int(n)
    if n < 0:
        raise ValueError(f"a permutation needs n >= 0, got {n}")
    if n > _PACKED_PERMUTATION_MAX:
        return jax.random.permutation(key, n).astype(jnp.int32)
    rounds, random_bits = permutation_rounds(n, random_bits)
    return _permutation(key, n, rounds, random_bits)


@functools.partial(jax.jit, static_argnums=(1, 2, 3))
def _permutation(key: Key, n: int, rounds: int, random_bits: int) -> Array:
    if n <= 1:
        return jnp.arange(n, dtype=jnp.int32)
    position_bits = max(1, (n - 1).bit_length())
    low = jnp.uint32((1 << position_bits) - 1)
    # The kept random bits sit just above the position bits; any others are zero.
    high = jnp.uint32(((1 << random_bits) - 1) << position_bits)
    positions = jnp.arange(n, dtype=jnp.uint32)
    words = _random_bits(key, (rounds, n))
    perm = None
    for k in range(rounds):
        moved = (jax.lax.sort((words[k] & high) | positions) & low).astype(jnp.int32)
        perm = moved if perm is None else perm[moved]
    return perm
