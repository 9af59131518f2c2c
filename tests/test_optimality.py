import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc import optimality as opt

TRANSFORMS = {
    "exp_norm": opt.exponential(temperature=0.3, normalize=True),
    "exp_raw": opt.exponential(temperature=2.0, normalize=False),
    "elites": opt.elites(elite_fraction=0.25),
    "prop": opt.proportional(),
    "rank": opt.rank_weights(),
}


@pytest.fixture
def costs(key):
    return jax.random.normal(key, (16,)) * 5.0 + 3.0


@pytest.mark.parametrize("name", sorted(TRANSFORMS))
def test_weights_normalised_and_shift_invariant(name, costs):
    transform = TRANSFORMS[name]
    log_w = opt.normalize(transform(costs))
    shifted = opt.normalize(transform(costs + 123.0))
    # Tolerance: float32 rounding of costs ~1e2 after the shift.
    np.testing.assert_allclose(np.exp(log_w).sum(), 1.0, rtol=1e-5)
    np.testing.assert_allclose(np.exp(log_w), np.exp(shifted), atol=1e-4)
    assert np.all(np.isfinite(np.exp(log_w)))


@pytest.mark.parametrize("name", sorted(TRANSFORMS))
def test_weights_prefer_lower_costs(name, costs):
    w = np.exp(opt.normalize(TRANSFORMS[name](costs)))
    order = np.argsort(np.asarray(costs))
    assert np.all(np.diff(w[order]) <= 1e-7)  # monotone non-increasing in cost


def test_exponential_limits(costs):
    hot = np.exp(opt.normalize(opt.exponential(temperature=1e8)(costs)))
    np.testing.assert_allclose(hot, np.full(16, 1 / 16), rtol=1e-5)
    cold = np.exp(opt.normalize(opt.exponential(temperature=1e-8)(costs)))
    assert cold[int(np.argmin(np.asarray(costs)))] == pytest.approx(1.0)


def test_exponential_normalised_is_eq34(costs):
    lam = 0.1
    c = np.asarray(costs, np.float64)
    expected = np.exp(-(c - c.min()) / (c.max() - c.min()) / lam)  # eq. (34), r = -c
    got = np.exp(np.asarray(opt.exponential(temperature=lam)(costs), np.float64))
    np.testing.assert_allclose(got, expected, rtol=1e-4)


def test_elites_count_and_ties():
    costs = jnp.array([3.0, 1.0, 1.0, 2.0, 5.0, 0.5])
    log_f = opt.elites(num_elites=3)(costs)
    chosen = np.flatnonzero(np.isfinite(np.asarray(log_f)))
    assert sorted(chosen.tolist()) == [1, 2, 5]


def test_cmaes_weights_hand_computed():
    # Hansen's tutorial eq. (49)-(53) for lambda = 8: mu = 4, w'_i = ln(4.5) - ln(i).
    raw = np.array([math.log(4.5) - math.log(i) for i in range(1, 5)])
    expected = np.concatenate([raw / raw.sum(), np.zeros(4)])
    np.testing.assert_allclose(np.asarray(opt.cmaes_weights(8)), expected, rtol=1e-6)
    costs = jnp.array([7.0, 0.0, 5.0, 1.0, 6.0, 2.0, 4.0, 3.0])
    w = np.exp(np.asarray(opt.normalize(opt.rank_weights()(costs))))
    np.testing.assert_allclose(w[np.argsort(np.asarray(costs))], expected, atol=1e-6)


def test_nonfinite_costs_get_zero_weight():
    costs = opt.sanitize(jnp.array([1.0, jnp.nan, 2.0, -jnp.inf, jnp.inf]))
    assert np.all(np.asarray(costs)[1:4:2] == np.inf)
    for transform in TRANSFORMS.values():
        w = np.exp(np.asarray(opt.normalize(transform(costs))))
        assert np.all(np.isfinite(w)) and w[1] == 0 and w[3] == 0 and w[4] == 0


def test_all_nonfinite_gives_uniform_not_nan():
    costs = jnp.full((5,), jnp.inf)
    for transform in TRANSFORMS.values():
        log_w = np.asarray(opt.normalize(transform(costs)))
        np.testing.assert_allclose(np.exp(log_w), np.full(5, 0.2), rtol=1e-6)


def test_mean_likelihood_dominates_mean_cost(key):
    # Jensen (app. B): f = exp(r / lam) is convex, so W = E[f(r)] >= W' = f(E[r]).
    costs = jax.random.normal(key, (32, 8)) * 2.0
    lam = 0.7

    def f(c):
        return -c / lam  # log f for f(r) = exp(r / lam), r = -c

    log_w = opt.log_likelihood(costs, f, likelihood="mean_likelihood")
    log_w_prime = opt.log_likelihood(costs, f, likelihood="mean_cost")
    assert np.all(np.asarray(log_w) >= np.asarray(log_w_prime) - 1e-5)
    # Equality for zero-variance returns.
    flat = jnp.broadcast_to(costs[:, :1], costs.shape)
    np.testing.assert_allclose(
        opt.log_likelihood(flat, f, likelihood="mean_likelihood"),
        opt.log_likelihood(flat, f, likelihood="mean_cost"),
        atol=1e-5,
    )
    # The library's transform differs from f only by a constant shift per call.
    diff = np.asarray(
        opt.exponential(temperature=lam, normalize=False)(costs) - f(costs)
    )
    np.testing.assert_allclose(diff, diff.flat[0], atol=1e-4)


def test_entropy_bonus_range(key):
    neg_log_q = jax.random.normal(key, (50,)) * 10.0
    kappa = 0.5
    bonus = np.exp(np.asarray(opt.entropy_bonus(neg_log_q, kappa)))
    assert bonus.min() == pytest.approx(1.0) and bonus.max() == pytest.approx(
        math.exp(kappa)
    )
    assert np.all((bonus >= 1.0) & (bonus <= math.exp(kappa) + 1e-6))
    # The least probable sample (largest -log q) gets the largest bonus.
    assert int(np.argmax(bonus)) == int(np.argmax(np.asarray(neg_log_q)))


def test_ess_limits():
    n = 10
    uniform = jnp.full((n,), -math.log(n))
    onehot = jnp.full((n,), -jnp.inf).at[3].set(0.0)
    assert float(opt.effective_sample_size(uniform)) == pytest.approx(n, rel=1e-5)
    assert float(opt.effective_sample_size(onehot)) == pytest.approx(1.0)


def test_bad_arguments():
    with pytest.raises(ValueError, match="temperature"):
        opt.exponential(temperature=0.0)
    with pytest.raises(ValueError, match="elite_fraction"):
        opt.elites(elite_fraction=1.5)
    with pytest.raises(ValueError, match="likelihood"):
        opt.log_likelihood(jnp.zeros((2, 2)), opt.proportional(), likelihood="bogus")
