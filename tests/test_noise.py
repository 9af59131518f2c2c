"""The planners' base-noise generators (vimpc.noise): Philox known answers, an
independent integer reference, statistical tests of the normals, and invariance
under jit, vmap and scan; the ensemble's permutation (vimpc.noise.permutation)."""

import math
import statistics

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc import noise

# Random123's known-answer vectors of Philox-4x32-10 (kat_vectors):
# (counter words, key words) -> output words.
KAT = [
    ((0, 0, 0, 0), (0, 0), (0x6627E8D5, 0xE169C58D, 0xBC57AC4C, 0x9B00DBD8)),
    (
        (0xFFFFFFFF,) * 4,
        (0xFFFFFFFF,) * 2,
        (0x408F276D, 0x41C83B0E, 0xA20BC7C6, 0x6D5451FD),
    ),
    (
        (0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344),
        (0xA4093822, 0x299F31D0),
        (0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1),
    ),
]


def reference_philox(counter, key):
    """Philox-4x32-10 with Python integers (exact 64-bit products)."""
    mask = 0xFFFFFFFF
    c = list(counter)
    k0, k1 = key
    for _ in range(10):
        p0 = 0xD2511F53 * c[0]
        p1 = 0xCD9E8D57 * c[2]
        c = [
            ((p1 >> 32) ^ c[1] ^ k0) & mask,
            p1 & mask,
            ((p0 >> 32) ^ c[3] ^ k1) & mask,
            p0 & mask,
        ]
        k0 = (k0 + 0x9E3779B9) & mask
        k1 = (k1 + 0xBB67AE85) & mask
    return c


def jnp_philox(counter, key):
    counters = [jnp.asarray([w], jnp.uint32) for w in counter]
    keys = tuple(jnp.asarray(w, jnp.uint32) for w in key)
    return [int(w[0]) for w in noise.philox4x32(counters, keys)]


@pytest.mark.parametrize("counter, key, expected", KAT)
def test_philox_known_answers(counter, key, expected):
    assert reference_philox(counter, key) == list(expected)
    assert jnp_philox(counter, key) == list(expected)


def test_philox_matches_integer_reference():
    rng = np.random.default_rng(0)
    words = rng.integers(0, 2**32, size=(64, 6), dtype=np.uint64)
    counters = [jnp.asarray(words[:, i], jnp.uint32) for i in range(4)]
    keys = (jnp.asarray(words[:, 4], jnp.uint32), jnp.asarray(words[:, 5], jnp.uint32))
    got = np.stack([np.asarray(w) for w in noise.philox4x32(counters, keys)], axis=1)
    for row, out in zip(words.tolist(), got.tolist(), strict=True):
        assert reference_philox(row[:4], row[4:]) == out


@pytest.fixture(scope="module", params=["philox", "fast"])
def normals(request):
    """2**20 normals of one fixed key from each of vimpc's own generators, float64."""
    z = noise.normal(jax.random.key(7), (2**20,), generator=request.param)
    return np.asarray(z, np.float64)


def test_normal_moments(normals):
    # Sample moments of n standard normals: mean sd 1/sqrt(n), variance sd
    # sqrt(2/n), skewness sd sqrt(6/n), kurtosis sd sqrt(24/n); 5 sd each (a fixed
    # key, so the test is deterministic; 5 sd leaves no room for a real bias).
    n = normals.size
    assert abs(normals.mean()) < 5 / math.sqrt(n)
    assert abs(normals.var() - 1) < 5 * math.sqrt(2 / n)
    z = (normals - normals.mean()) / normals.std()
    assert abs(np.mean(z**3)) < 5 * math.sqrt(6 / n)
    assert abs(np.mean(z**4) - 3) < 5 * math.sqrt(24 / n)


def test_normal_correlations(normals):
    # Lagged autocorrelations of the flat stream, including the lags that pair the
    # words of one block (n / 4 apart for Philox's four, n / 2 for "fast"'s two).
    n = normals.size
    num_blocks = n // 4
    for lag in (1, 2, 3, 4, 7, 64, num_blocks, 2 * num_blocks):
        r = np.corrcoef(normals[:-lag], normals[lag:])[0, 1]
        assert abs(r) < 5 / math.sqrt(n - lag), lag
    # Squares too: dependent words would show up as correlated magnitudes.
    sq = normals**2
    for lag in (1, num_blocks):
        r = np.corrcoef(sq[:-lag], sq[lag:])[0, 1]
        assert abs(r) < 5 / math.sqrt(n - lag), lag


def chi_square_threshold(dof: int, sds: float = 6.0) -> float:
    """Mean + ``sds`` standard deviations of a chi-square with ``dof`` (large dof)."""
    return dof + sds * math.sqrt(2 * dof)


def test_normal_chi_square(normals):
    # Through the normal CDF the draws should be uniform on [0, 1]: 200 bins.
    erf = np.vectorize(math.erf)
    u = 0.5 * (1 + erf(normals[: 2**18] / math.sqrt(2)))
    counts = np.bincount(np.minimum((u * 200).astype(int), 199), minlength=200)
    expected = u.size / 200
    stat = np.sum((counts - expected) ** 2 / expected)
    assert stat < chi_square_threshold(199)


def test_normal_pairs_chi_square(normals):
    # Successive pairs on a 16 x 16 grid of normal-CDF cells: catches dependence
    # between neighbours that the marginal test cannot see.
    erf = np.vectorize(math.erf)
    u = 0.5 * (1 + erf(normals[: 2**18] / math.sqrt(2)))
    cells = np.minimum((u * 16).astype(int), 15)
    pairs = cells[0::2] * 16 + cells[1::2]
    counts = np.bincount(pairs, minlength=256)
    expected = pairs.size / 256
    stat = np.sum((counts - expected) ** 2 / expected)
    assert stat < chi_square_threshold(255)


def test_raw_words_chi_square():
    # The top byte of each output word of 2**16 blocks, over all four words.
    words = noise.bits(jax.random.key(3), 2**16)
    top = np.concatenate([np.asarray(w) >> 24 for w in words])
    counts = np.bincount(top, minlength=256)
    expected = top.size / 256
    stat = np.sum((counts - expected) ** 2 / expected)
    assert stat < chi_square_threshold(255)
    # Every bit is set about half of the time.
    all_words = np.concatenate([np.asarray(w) for w in words]).astype(np.uint64)
    for bit in range(32):
        frac = np.mean((all_words >> np.uint64(bit)) & np.uint64(1))
        assert abs(frac - 0.5) < 5 * 0.5 / math.sqrt(all_words.size), bit


@pytest.mark.parametrize("generator", noise.GENERATORS)
def test_same_under_jit_vmap_scan(generator):
    shape = (6, 5, 3)
    keys = jax.random.split(jax.random.key(11), 4)

    def draw(k):
        return noise.normal(k, shape, jnp.float32, generator=generator)

    eager = np.stack([np.asarray(draw(k)) for k in keys])
    np.testing.assert_array_equal(np.asarray(jax.jit(jax.vmap(draw))(keys)), eager)

    def body(carry, k):
        return carry, draw(k)

    _, scanned = jax.lax.scan(body, 0, keys)
    np.testing.assert_array_equal(np.asarray(scanned), eager)
    # Same key, same numbers; different keys, different numbers.
    np.testing.assert_array_equal(np.asarray(draw(keys[0])), eager[0])
    assert not np.allclose(eager[0], eager[1])


# Random123's known-answer vectors of Threefry-2x32-20: (counter, key) -> output.
THREEFRY_KAT = [
    ((0, 0), (0, 0), (0x6B200159, 0x99BA4EFE)),
    ((0xFFFFFFFF,) * 2, (0xFFFFFFFF,) * 2, (0x1CB996FC, 0xBB002BE7)),
    ((0x243F6A88, 0x85A308D3), (0x13198A2E, 0x03707344), (0xC4923A9C, 0x483DF7A0)),
]


@pytest.mark.parametrize("counter, key_words, expected", THREEFRY_KAT)
def test_threefry_known_answers(counter, key_words, expected):
    out = noise.threefry2x32(
        tuple(jnp.uint32(w) for w in key_words),
        tuple(jnp.asarray([w], jnp.uint32) for w in counter),
    )
    assert tuple(int(w[0]) for w in out) == expected


@pytest.mark.parametrize(
    "shape", [(1,), (7, 3), (1000, 30, 2), (4096, 64, 2), (3, 1, 5, 2)]
)
@pytest.mark.parametrize("seed", [0, 2**40 + 7])
def test_threefry_is_jax_random_normal(seed, shape):
    # Bit for bit, with typed and raw keys, eager and jitted.
    for key in (jax.random.key(seed), jax.random.PRNGKey(seed)):
        want = np.asarray(jax.random.normal(key, shape, jnp.float32))
        got = noise.normal(key, shape, jnp.float32, generator="threefry")
        np.testing.assert_array_equal(np.asarray(got), want)
        jitted = jax.jit(lambda k: noise.normal(k, shape, generator="threefry"))
        np.testing.assert_array_equal(np.asarray(jitted(key)), want)


@pytest.mark.parametrize("shape", [(1,), (7, 3), (50, 1500, 2)])
def test_uniform_is_jax_random_uniform(shape):
    # Bit for bit, eager, jitted and under vmap, with scalar and per-element ranges;
    # another key implementation falls back to jax.random itself.
    low = jnp.linspace(-1.0, 0.5, shape[-1])
    high = low + 0.7
    for key in (jax.random.key(4), jax.random.PRNGKey(2**40 + 3)):
        for lo, hi in ((0.0, 1.0), (-1.0, 1.0), (low, high)):
            want = np.asarray(jax.random.uniform(key, shape, jnp.float32, lo, hi))
            got = noise.uniform(key, shape, jnp.float32, lo, hi)
            np.testing.assert_array_equal(np.asarray(got), want)
            jitted = jax.jit(
                lambda k, lo=lo, hi=hi: noise.uniform(k, shape, minval=lo, maxval=hi)
            )
            np.testing.assert_array_equal(np.asarray(jitted(key)), want)
    keys = jax.random.split(jax.random.key(5), 3)
    np.testing.assert_array_equal(
        np.asarray(jax.jit(jax.vmap(lambda k: noise.uniform(k, shape)))(keys)),
        np.asarray(jax.vmap(lambda k: jax.random.uniform(k, shape))(keys)),
    )
    rbg = jax.random.key(3, impl="rbg")
    np.testing.assert_array_equal(
        np.asarray(noise.uniform(rbg, shape)),
        np.asarray(jax.random.uniform(rbg, shape)),
    )


def test_truncated_normal_is_jax_random_truncated_normal():
    # The same inverse-CDF draw: bit for bit eagerly; under jit XLA may evaluate
    # erf / erfinv in another fusion, so to within a few ulp there.
    shape = (64, 2)
    lower = jnp.broadcast_to(jnp.asarray([-2.0, -0.3]), shape)
    upper = jnp.broadcast_to(jnp.asarray([0.5, 3.0]), shape)
    key = jax.random.key(8)
    want = np.asarray(jax.random.truncated_normal(key, lower, upper, shape))
    got = np.asarray(noise.truncated_normal(key, lower, upper, shape))
    np.testing.assert_array_equal(got, want)
    jitted = jax.jit(lambda k: noise.truncated_normal(k, lower, upper, shape))(key)
    np.testing.assert_allclose(np.asarray(jitted), want, rtol=1e-6, atol=1e-7)
    assert np.all(got > np.asarray(lower)) and np.all(got < np.asarray(upper))


@pytest.mark.parametrize("num", [1, 2, 3, 500])
def test_split_is_jax_random_split(num):
    for key in (jax.random.key(9), jax.random.PRNGKey(9), jax.random.key(2**50 + 1)):
        got, want = noise.split(key, num), jax.random.split(key, num)
        assert got.dtype == want.dtype and got.shape == want.shape
        if jnp.issubdtype(want.dtype, jax.dtypes.prng_key):
            got, want = jax.random.key_data(got), jax.random.key_data(want)
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    keys = jax.random.split(jax.random.key(0), 4)
    batched = jax.jit(jax.vmap(lambda k: noise.split(k, 7)))(keys)
    np.testing.assert_array_equal(
        np.asarray(jax.random.key_data(batched)),
        np.asarray(
            jax.random.key_data(jax.vmap(lambda k: jax.random.split(k, 7))(keys))
        ),
    )


def test_threefry_under_vmap_and_scan_is_jax_random_normal():
    keys = jax.random.split(jax.random.key(5), 6)
    want = np.asarray(jax.vmap(lambda k: jax.random.normal(k, (40, 3)))(keys))
    got = jax.jit(jax.vmap(lambda k: noise.normal(k, (40, 3), generator="threefry")))
    np.testing.assert_array_equal(np.asarray(got(keys)), want)
    _, scanned = jax.lax.scan(
        lambda c, k: (c, noise.normal(k, (40, 3), generator="threefry")), 0, keys
    )
    np.testing.assert_array_equal(np.asarray(scanned), want)


@pytest.mark.parametrize(
    "impl, dtype",
    [
        ("rbg", jnp.float32),  # another PRNG: jax's own numbers
        ("threefry4x32", jnp.float32),  # another Threefry (where JAX has it)
        ("threefry2x32", jnp.bfloat16),  # not float32: jax's own
        ("threefry2x32", jnp.float16),
    ],
)
def test_threefry_falls_back_to_jax_random_normal(impl, dtype):
    try:
        key = jax.random.key(3, impl=impl)
    except (ValueError, KeyError, TypeError):
        pytest.skip(f"this JAX has no {impl} PRNG")
    np.testing.assert_array_equal(
        np.asarray(noise.normal(key, (9, 2), dtype, generator="threefry")),
        np.asarray(jax.random.normal(key, (9, 2), dtype)),
    )
    if dtype == jnp.float32:
        np.testing.assert_array_equal(
            np.asarray(jax.random.key_data(noise.split(key, 3))),
            np.asarray(jax.random.key_data(jax.random.split(key, 3))),
        )


@pytest.mark.parametrize("shape", [(0,), (1,), (5,), (3, 7, 2)])
@pytest.mark.parametrize("dtype", [jnp.float32, jnp.bfloat16, jnp.float16])
@pytest.mark.parametrize("generator", ["philox", "fast"])
def test_shapes_and_dtypes(key, shape, dtype, generator):
    z = noise.normal(key, shape, dtype, generator=generator)
    assert z.shape == shape and z.dtype == dtype
    assert bool(jnp.all(jnp.isfinite(z)))


def reference_erfinv(x):
    """erfinv through the standard library's normal quantile, in float64."""
    dist = statistics.NormalDist()
    return np.array([dist.inv_cdf((1 + v) / 2) / math.sqrt(2) for v in x.tolist()])


def test_erfinv_float32_against_the_normal_quantile():
    # The grid of the generators' inputs, u = (k + 1/2) 2**-23 - 1, at both ends,
    # around 0 and around the branch point w = 5 (|x| near 0.9966), plus random
    # points: relative error within 1e-6.
    k = np.concatenate(
        [np.arange(64), 2**23 + np.arange(-32, 32), 2**24 - 1 - np.arange(64)]
    )
    grid = (k + 0.5) * 2.0**-23 - 1
    branch = np.linspace(0.9960, 0.9972, 200)
    rand = np.random.default_rng(0).uniform(-1, 1, 2000)
    x = np.concatenate([grid, branch, -branch, rand]).astype(np.float32)
    got = np.asarray(jax.jit(noise.erfinv_float32)(jnp.asarray(x)), np.float64)
    ref = reference_erfinv(x.astype(np.float64))
    np.testing.assert_allclose(got, ref, rtol=1e-6, atol=0)


def test_fast_generator_is_threefry_words_through_the_quantile():
    # "fast": block b of Threefry-2x32-20 at counter (0, b); word 0 of all blocks,
    # then word 1; each word's top 24 bits k give u = (k + 1/2) 2**-23 - 1 and the
    # normal sqrt(2) erfinv(u). Rebuilt here from the words and the float64 quantile.
    key = jax.random.key(12)
    size = 2 * 37 + 1  # odd: the last block's word 1 is cut off
    blocks = (size + 1) // 2
    counter = jnp.arange(blocks, dtype=jnp.uint32)
    words = noise.threefry2x32(
        noise._key_words(key), (jnp.zeros_like(counter), counter)
    )
    flat = np.concatenate([np.asarray(w) for w in words])[:size].astype(np.int64)
    u = ((flat >> 8) + 0.5) * 2.0**-23 - 1
    ref = math.sqrt(2) * reference_erfinv(u)
    got = np.asarray(noise.normal(key, (5, 15), generator="fast"), np.float64)
    np.testing.assert_allclose(got.reshape(-1), ref, rtol=2e-6, atol=1e-7)


def test_prefix_property_and_raw_keys(key):
    # A longer draw starts with different blocks only in the layout, not the values
    # of a block: block b always gives the same four words.
    words_a = noise.bits(key, 8)
    words_b = noise.bits(key, 16)
    for a, b in zip(words_a, words_b, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b)[:8])
    raw = jax.random.key_data(key)
    np.testing.assert_array_equal(
        np.asarray(noise.normal(raw, (9,), generator="philox")),
        np.asarray(noise.normal(key, (9,), generator="philox")),
    )


def test_default_generator_selection(monkeypatch):
    monkeypatch.delenv(noise.ENV_VAR, raising=False)
    assert noise.default_generator() == noise.DEFAULT_GENERATOR
    monkeypatch.setenv(noise.ENV_VAR, "philox")
    assert noise.default_generator() == "philox"
    with noise.use_generator("threefry"):
        assert noise.default_generator() == "threefry"
    assert noise.default_generator() == "philox"
    monkeypatch.setenv(noise.ENV_VAR, "mt19937")
    with pytest.raises(ValueError, match="VIMPC_NOISE_GENERATOR.*'mt19937'"):
        noise.default_generator()
    with pytest.raises(ValueError, match="unknown noise generator 'x'"):
        noise.normal(jax.random.key(0), (2,), generator="x")


# -- the permutation of the ensemble's TS1 ------------------------------------------


def reference_permutation(key, n, random_bits=None):
    """NumPy: one stable argsort per round by that round's kept random bits."""
    rounds, random_bits = noise.permutation_rounds(n, random_bits)
    words = np.asarray(jax.random.bits(key, (rounds, n), jnp.uint32)).astype(np.int64)
    position_bits = max(1, (n - 1).bit_length())
    order = np.arange(n)
    for w in words:
        kept = (w >> position_bits) & ((1 << random_bits) - 1)
        order = order[np.argsort(kept, kind="stable")]
    return order


@pytest.mark.parametrize("n", [0, 1, 2, 3, 7, 64, 65, 500, 1000, 10_000])
def test_permutation_is_a_permutation_and_matches_stable_sorts(n):
    key = jax.random.key(n)
    perm = noise.permutation(key, n)
    assert perm.shape == (n,) and perm.dtype == jnp.int32
    np.testing.assert_array_equal(np.sort(np.asarray(perm)), np.arange(n))
    if n > 1:
        np.testing.assert_array_equal(perm, reference_permutation(key, n))


@pytest.mark.parametrize("random_bits", [1, 2, 5])
def test_permutation_ties_keep_the_previous_rounds_order(random_bits):
    # Few random bits per round: ties in every round, which the stable reference
    # resolves by the previous round's order, as the packed sort must.
    for seed in range(5):
        key = jax.random.key(seed)
        perm = noise.permutation(key, 50, random_bits=random_bits)
        np.testing.assert_array_equal(perm, reference_permutation(key, 50, random_bits))


def test_permutation_rounds_follow_the_n_cubed_rule():
    assert noise.permutation_rounds(500) == (2, 23)
    assert noise.permutation_rounds(10_000) == (3, 18)
    for n in (2, 3, 100, 4097, 10_000, 2**20):
        rounds, bits = noise.permutation_rounds(n)
        assert rounds * bits >= 3 * math.log2(n) > (rounds - 1) * bits
        assert bits + max(1, (n - 1).bit_length()) == 32


def test_permutation_of_four_is_uniform_over_all_24():
    keys = jax.random.split(jax.random.key(5), 48_000)
    perms = np.asarray(jax.vmap(lambda k: noise.permutation(k, 4))(keys))
    codes = perms @ np.array([64, 16, 4, 1])
    _, counts = np.unique(codes, return_counts=True)
    assert counts.size == 24
    expected = perms.shape[0] / 24
    stat = np.sum((counts - expected) ** 2 / expected)
    assert stat < chi_square_threshold(23)


def test_permutation_blocks_are_uniform_per_element():
    # TS1's use: n = 1000 rows in E = 5 blocks (two rounds); each element lands in
    # each block 1/5 of the time, and two given elements share a block 199/999.
    n, blocks, draws = 1000, 5, 2000
    keys = jax.random.split(jax.random.key(8), draws)
    perms = np.asarray(jax.vmap(lambda k: noise.permutation(k, n))(keys))
    block_of = np.empty_like(perms)
    rows = np.arange(draws)[:, None]
    block_of[rows, perms] = np.arange(n)[None] // (n // blocks)
    counts = np.stack([np.bincount(b, minlength=blocks) for b in block_of.T])
    expected = draws / blocks
    stat = np.sum((counts - expected) ** 2 / expected)
    assert stat < chi_square_threshold(n * (blocks - 1))
    share = np.mean(block_of[:, 0::2] == block_of[:, 1::2])
    p = (n // blocks - 1) / (n - 1)
    assert abs(share - p) < 6 * math.sqrt(p * (1 - p) / block_of[:, 0::2].size)


def test_permutation_same_under_jit_vmap_scan():
    keys = jax.random.split(jax.random.key(2), 3)
    eager = np.stack([np.asarray(noise.permutation(k, 37)) for k in keys])
    np.testing.assert_array_equal(
        jax.jit(jax.vmap(lambda k: noise.permutation(k, 37)))(keys), eager
    )
    _, scanned = jax.lax.scan(lambda c, k: (c, noise.permutation(k, 37)), 0, keys)
    np.testing.assert_array_equal(scanned, eager)
    raw = jax.random.key_data(keys[0])
    np.testing.assert_array_equal(noise.permutation(raw, 37), eager[0])


def test_permutation_bad_sizes_and_the_large_fallback(monkeypatch):
    with pytest.raises(ValueError, match="n >= 0, got -1"):
        noise.permutation(jax.random.key(0), -1)
    with pytest.raises(ValueError, match="random_bits must be in 1..25 for n = 100"):
        noise.permutation(jax.random.key(0), 100, random_bits=26)
    monkeypatch.setattr(noise, "_PACKED_PERMUTATION_MAX", 32)
    key = jax.random.key(4)
    np.testing.assert_array_equal(
        noise.permutation(key, 40), jax.random.permutation(key, 40)
    )
