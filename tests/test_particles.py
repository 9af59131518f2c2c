"""Shared particle machinery: closed forms of roll, shift, steps, resampling, posterior."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from vimpc import optimality as opt
from vimpc.particles import (
    ascent_step,
    check_fill,
    check_nominal,
    init_opt_state,
    particle_components,
    particle_posterior,
    prefix_sum,
    resample,
    roll,
    shift_sequences,
    take_rows,
    uniform_log_weights,
)

H, NU, K = 5, 2, 3

# Jitted once per configuration: op-by-op eager dispatch compiles every small op.
jposterior = jax.jit(
    particle_posterior, static_argnums=3, static_argnames=("by_weight", "noise_std")
)
jresample = jax.jit(resample, static_argnums=(2, 3))


def sequences(shape):
    return jnp.arange(math.prod(shape), dtype=jnp.float32).reshape(shape)


# --- roll and shift -----------------------------------------------------------------


def test_roll_by_zero_is_identity_and_by_horizon_leaves_only_fill():
    seq = sequences((H, NU))
    assert roll(seq, 0, "last") is seq
    fill = jnp.asarray([7.0, -7.0])
    np.testing.assert_array_equal(roll(seq, H, fill), np.tile([7.0, -7.0], (H, 1)))
    np.testing.assert_array_equal(roll(seq, H + 4, "last"), np.tile(seq[-1], (H, 1)))


def test_roll_drops_the_front_and_repeats_the_last_step():
    seq = sequences((H, NU))
    expected = np.concatenate([np.asarray(seq[2:]), np.tile(seq[-1], (2, 1))])
    out = roll(seq, 2, "last")
    np.testing.assert_array_equal(out, expected)
    assert out.dtype == seq.dtype
    with pytest.raises(ValueError, match="num_steps must be >= 0"):
        roll(seq, -1, "last")


def test_shift_sequences_rolls_sequence_leaves_only():
    # K = H on purpose: the per-particle leaf [H, H, nu] must roll along axis 1.
    batch = sequences((H, H, NU))
    one = sequences((H, NU))
    count = jnp.asarray(4, jnp.int32)
    weights = jnp.ones((H,), jnp.float32)
    tree = {"batch": batch, "one": one, "count": count, "w": weights, "none": None}
    out = jax.jit(
        lambda t: shift_sequences(t, 1, "init", shape=(H, H, NU), init_value=0.5)
    )(tree)
    np.testing.assert_array_equal(
        out["batch"],
        np.concatenate([np.asarray(batch[:, 1:]), np.full((H, 1, NU), 0.5)], axis=1),
    )
    np.testing.assert_array_equal(
        out["one"], np.concatenate([np.asarray(one[1:]), np.full((1, NU), 0.5)])
    )
    np.testing.assert_array_equal(out["count"], count)
    np.testing.assert_array_equal(out["w"], weights)
    assert out["none"] is None
    assert shift_sequences(tree, 0, "last", shape=(H, H, NU)) is tree
    # "last" on a per-particle leaf repeats each particle's own last step.
    last = jax.jit(lambda b: shift_sequences(b, H, "last", shape=(H, H, NU)))(batch)
    np.testing.assert_array_equal(last, np.repeat(np.asarray(batch[:, -1:]), H, axis=1))


def test_shift_sequences_checks_its_arguments():
    with pytest.raises(ValueError, match="num_steps must be >= 0"):
        shift_sequences(sequences((H, NU)), -1, "last", shape=(H, NU))
    with pytest.raises(ValueError, match=r"fill must be one of \('last', 'init'\)"):
        shift_sequences(sequences((H, NU)), 1, "zero", shape=(H, NU))


def test_checks_name_the_problem():
    check_fill("last")
    check_fill("init")
    with pytest.raises(ValueError, match="got 'first'"):
        check_fill("first")
    check_nominal(None, H, NU)
    check_nominal(jnp.zeros((H, NU)), H, NU)
    with pytest.raises(ValueError, match=r"nominal must have shape \[5, 2\].*\(2, 5\)"):
        check_nominal(jnp.zeros((NU, H)), H, NU)


# --- optimiser step -----------------------------------------------------------------


def test_ascent_step_plain_and_sgd_agree_and_clip():
    particles = 0.1 * sequences((K, H, NU)) / (K * H * NU)
    phi = jnp.ones_like(particles)
    sgd = optax.sgd(0.25)
    assert init_opt_state(None, particles) == ()

    @jax.jit
    def steps(particles, phi):
        plain = ascent_step(particles, phi, (), optimizer=None, step_size=0.25)
        # SGD minimises: given -phi it steps +lr phi, the plain step.
        state = init_opt_state(sgd, particles)
        moved = ascent_step(particles, phi, state, optimizer=sgd, step_size=1.0)
        far = ascent_step(particles, phi, (), optimizer=None, step_size=10.0)
        return plain, moved[0], far[0]

    (plain, state), moved, far = steps(particles, phi)
    np.testing.assert_array_equal(plain, np.clip(particles + 0.25 * phi, -1.0, 1.0))
    assert state == ()
    np.testing.assert_allclose(moved, plain, rtol=1e-6, atol=1e-7)  # rounding
    np.testing.assert_array_equal(far, 1.0)  # a long step ends on the box


# --- resampling ---------------------------------------------------------------------


def test_systematic_counts_are_floor_or_ceil_of_num_times_weight():
    w = np.asarray([0.05, 0.3, 0.15, 0.5], np.float32)
    num = 37
    keys = jax.random.split(jax.random.key(0), 8)
    draws = jax.jit(jax.vmap(lambda k: resample(k, jnp.log(w), "systematic", num)))(
        keys
    )
    assert draws.shape == (8, num) and draws.dtype == jnp.int32
    target = num * w.astype(np.float64)
    for idx in np.asarray(draws):
        counts = np.bincount(idx, minlength=w.size)
        assert np.all(counts >= np.floor(target - 1e-6))
        assert np.all(counts <= np.ceil(target + 1e-6))


def test_systematic_is_identity_for_uniform_weights():
    idx = jresample(jax.random.key(0), jnp.zeros((64,), jnp.float32), "systematic")
    np.testing.assert_array_equal(np.asarray(idx), np.arange(64))


@pytest.mark.parametrize("method", ["multinomial", "systematic"])
def test_resampling_preserves_weighted_mean(method):
    n = 20000
    key_x, key_w, key_r = jax.random.split(jax.random.key(3), 3)
    x = jax.random.normal(key_x, (n,), jnp.float32)
    log_w = 2.0 * jax.random.normal(key_w, (n,), jnp.float32)
    w = np.exp(np.asarray(opt.normalize(log_w), np.float64))
    xs = np.asarray(x, np.float64)
    mean = np.sum(w * xs)
    var = np.sum(w * (xs - mean) ** 2)
    idx = np.asarray(resample(key_r, log_w, method))
    assert idx.shape == (n,) and idx.min() >= 0 and idx.max() < n
    # Multinomial: the resampled mean has standard error sqrt(var / N); 5 standard
    # errors. Systematic resampling has a smaller variance, so the same bound holds.
    tol = 5.0 * math.sqrt(var / n)
    assert abs(xs[idx].mean() - mean) < tol
    # Each index is drawn about N w_i times (here for the heaviest particle).
    top = int(np.argmax(w))
    counts = np.bincount(idx, minlength=n)
    assert abs(counts[top] - n * w[top]) < 5.0 * math.sqrt(n * w[top]) + 1.0


def test_resample_ignores_minus_inf_and_survives_all_minus_inf():
    log_w = jnp.full((10,), -jnp.inf, jnp.float32).at[3].set(0.0)
    for method in ("multinomial", "systematic"):
        idx = jresample(jax.random.key(1), log_w, method)
        assert set(np.asarray(idx).tolist()) == {3}
        idx = jresample(
            jax.random.key(1), jnp.full((10,), -jnp.inf, jnp.float32), method
        )
        assert np.all((np.asarray(idx) >= 0) & (np.asarray(idx) < 10))
    with pytest.raises(ValueError, match="resampling"):
        resample(jax.random.key(0), log_w, "stratified")


@pytest.mark.parametrize("num", [1, 7, 1500])
def test_systematic_linear_pass_equals_the_binary_search(num):
    # Systematic resampling counts positions in one linear pass; it must give the
    # indices of searchsorted at the positions (i + u) / N, bit for bit, including
    # -inf weights, all -inf (uniform) and uniform weights, at the same CDF.
    search = jax.jit(
        lambda key, log_w: jnp.searchsorted(
            prefix_sum(jnp.exp(opt.normalize(log_w))).at[-1].set(jnp.inf),
            (jnp.arange(num, dtype=jnp.float32) + jax.random.uniform(key, ())) / num,
            side="right",
        ).astype(jnp.int32)
    )
    for seed in range(40):
        key_w, key = jax.random.split(jax.random.key(seed))
        log_w = [0.1, 3.0, 30.0][seed % 3] * jax.random.normal(key_w, (num,))
        if seed % 5 == 0:
            log_w = log_w.at[: num // 2].set(-jnp.inf)
        if seed % 7 == 0:
            log_w = jnp.full((num,), -jnp.inf)
        if seed % 11 == 0:
            log_w = jnp.zeros((num,))
        np.testing.assert_array_equal(
            np.asarray(jresample(key, log_w, "systematic", None)),
            np.asarray(search(key, log_w)),
        )


@pytest.mark.parametrize("num", [1, 63, 64, 65, 1500, 4097])
def test_prefix_sum_is_the_running_sum(num):
    # Against NumPy's float64 running sum: within float32 rounding of the total for
    # positive values, and exact for integer counts (the systematic pass's use).
    x = jax.random.uniform(jax.random.key(num), (num,), jnp.float32)
    got = np.asarray(jax.jit(prefix_sum)(x), np.float64)
    want = np.cumsum(np.asarray(x, np.float64))
    assert got.shape == (num,)
    np.testing.assert_allclose(got, want, rtol=0, atol=4e-7 * want[-1] * 2)
    counts = jax.random.randint(jax.random.key(1), (num,), 0, 5).astype(jnp.float32)
    np.testing.assert_array_equal(
        np.asarray(jax.jit(prefix_sum)(counts)), np.cumsum(np.asarray(counts))
    )


def test_take_rows_gathers_every_leaf():
    tree = (jnp.arange(4), {"x": jnp.arange(8).reshape(4, 2)}, None)
    rows, nested, none = jax.jit(take_rows)(tree, jnp.asarray([3, 3, 0]))
    np.testing.assert_array_equal(rows, [3, 3, 0])
    np.testing.assert_array_equal(nested["x"], [[6, 7], [6, 7], [0, 1]])
    assert none is None


# --- posterior ----------------------------------------------------------------------


def test_posterior_of_a_single_particle_repeats_it():
    particle = sequences((1, H, NU)) / 100.0
    controls, log_w = jposterior(jax.random.key(0), particle, jnp.zeros((1,)), 4)
    np.testing.assert_array_equal(controls, np.repeat(np.asarray(particle), 4, axis=0))
    np.testing.assert_allclose(log_w, np.full(4, -math.log(4)), rtol=1e-6)
    drawn, drawn_w = jposterior(
        jax.random.key(0), particle, jnp.zeros((1,)), 4, by_weight=True
    )
    np.testing.assert_array_equal(drawn, controls)
    np.testing.assert_array_equal(drawn_w, uniform_log_weights(4, jnp.float32))


def test_posterior_enumerates_particles_and_shares_their_mass():
    particles = sequences((K, H, NU)) / 100.0
    log_weights = jnp.log(jnp.asarray([0.5, 0.3, 0.2], jnp.float32))
    num = 7  # particle 0 appears 3 times, particles 1 and 2 twice
    controls, log_w = jposterior(
        jax.random.key(1), particles, log_weights, num, noise_std=1e-3
    )
    # Row i is particle i mod K: the first K rows exactly, the others with policy
    # noise (std 1e-3, so within 0.01 of the particle: 10 standard deviations).
    np.testing.assert_array_equal(controls[:K], particles)
    copies = np.asarray(particles)[np.arange(K, num) % K]
    np.testing.assert_allclose(controls[K:], copies, atol=0.01)
    assert not np.any(np.asarray(controls[K:]) == copies)
    expected = np.asarray([0.5, 0.3, 0.2])[np.arange(num) % K] / [3, 2, 2, 3, 2, 2, 3]
    np.testing.assert_allclose(np.exp(log_w), expected, rtol=1e-5)


def test_posterior_by_weight_draws_only_the_weighted_particle():
    particles = sequences((K, H, NU))
    one_hot = jnp.asarray([-jnp.inf, 0.0, -jnp.inf], jnp.float32)
    controls, log_w = jposterior(
        jax.random.key(2), particles, one_hot, 5, by_weight=True
    )
    np.testing.assert_array_equal(controls, np.repeat(np.asarray(particles[1:2]), 5, 0))
    np.testing.assert_allclose(np.exp(log_w).sum(), 1.0, rtol=1e-6)


def test_particle_components_clip_and_exponentiate():
    particles = jnp.array([[[1.5, -0.2]], [[-3.0, 0.4]]])
    log_weights = jnp.log(jnp.array([0.25, 0.75]))
    means, weights = particle_components(particles, log_weights)
    np.testing.assert_allclose(means, [[[1.0, -0.2]], [[-1.0, 0.4]]], rtol=1e-6)
    np.testing.assert_allclose(weights, [0.25, 0.75], rtol=1e-6)
