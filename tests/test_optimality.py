import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc import optimality as opt

# Factories, called inside each test: a transform built at import time would be built
# before a mutation-testing run switches its mutant on.
TRANSFORMS = {
    "exp_norm": lambda: opt.exponential(temperature=0.3, normalize=True),
    "exp_raw": lambda: opt.exponential(temperature=2.0, normalize=False),
    "elites": lambda: opt.elites(elite_fraction=0.25),
    "prop": lambda: opt.proportional(),
    "rank": lambda: opt.rank_weights(),
}


@pytest.fixture
def costs(key):
    return jax.random.normal(key, (16,)) * 5.0 + 3.0


@pytest.mark.parametrize("name", sorted(TRANSFORMS))
def test_weights_normalised_and_shift_invariant(name, costs):
    transform = TRANSFORMS[name]()
    log_w = opt.normalize(transform(costs))
    shifted = opt.normalize(transform(costs + 123.0))
    # Tolerance: float32 rounding of costs ~1e2 after the shift.
    np.testing.assert_allclose(np.exp(log_w).sum(), 1.0, rtol=1e-5)
    np.testing.assert_allclose(np.exp(log_w), np.exp(shifted), atol=1e-4)
    assert np.all(np.isfinite(np.exp(log_w)))


@pytest.mark.parametrize("name", sorted(TRANSFORMS))
def test_weights_prefer_lower_costs(name, costs):
    w = np.exp(opt.normalize(TRANSFORMS[name]()(costs)))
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


@pytest.mark.parametrize("size, num_parents", [(7, None), (5, 1), (9, 9)])
def test_cmaes_weights_for_odd_sizes_one_parent_and_all_parents(size, num_parents):
    # mu = floor(lambda / 2) by default; mu = 1 puts all weight on the best; with
    # mu = lambda the raw weights past (lambda + 1) / 2 are clamped to a tiny positive.
    mu = size // 2 if num_parents is None else num_parents
    raw = np.array(
        [max(math.log((size + 1) / 2) - math.log(i), 1e-12) for i in range(1, mu + 1)]
    )
    expected = np.concatenate([raw / raw.sum(), np.zeros(size - mu)])
    got = np.asarray(opt.cmaes_weights(size, num_parents))
    np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-12)
    assert np.count_nonzero(got) == mu


def test_elites_default_is_the_top_ten_percent():
    costs = jnp.arange(50, dtype=jnp.float32)[::-1]  # the best five are the last five
    chosen = np.flatnonzero(np.isfinite(np.asarray(opt.elites()(costs))))
    assert chosen.tolist() == [45, 46, 47, 48, 49]


def test_exponential_default_temperature_is_one():
    costs = jnp.array([0.0, 1.0, 3.0, 0.5])
    for normalize in (True, False):
        np.testing.assert_array_equal(
            opt.exponential(normalize=normalize)(costs),
            opt.exponential(temperature=1.0, normalize=normalize)(costs),
        )
    # And it is not some other temperature: with normalize=False, log f = -r / 1.
    np.testing.assert_allclose(opt.exponential(normalize=False)(costs), -costs)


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
    for factory in TRANSFORMS.values():
        w = np.exp(np.asarray(opt.normalize(factory()(costs))))
        assert np.all(np.isfinite(w)) and w[1] == 0 and w[3] == 0 and w[4] == 0


def test_all_nonfinite_gives_uniform_not_nan():
    costs = jnp.full((5,), jnp.inf)
    for factory in TRANSFORMS.values():
        log_w = np.asarray(opt.normalize(factory()(costs)))
        np.testing.assert_allclose(np.exp(log_w), np.full(5, 0.2), rtol=1e-6)


def test_mean_likelihood_dominates_mean_cost(key):
    # Jensen (app. B): f = exp(r / lam) is convex, so W = E[f(r)] >= W' = f(E[r]).
    costs = jax.random.normal(key, (32, 8)) * 2.0
    lam = 0.7

    def f(c):
        return -c / lam  # log f for f(r) = exp(r / lam), r = -c

    log_w = opt.log_likelihood(costs, f, aggregation="mean_likelihood")
    log_w_prime = opt.log_likelihood(costs, f, aggregation="mean_cost")
    assert np.all(np.asarray(log_w) >= np.asarray(log_w_prime) - 1e-5)
    # Equality for zero-variance returns.
    flat = jnp.broadcast_to(costs[:, :1], costs.shape)
    np.testing.assert_allclose(
        opt.log_likelihood(flat, f, aggregation="mean_likelihood"),
        opt.log_likelihood(flat, f, aggregation="mean_cost"),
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
    with pytest.raises(ValueError, match="elite_fraction must be in"):
        opt.elites(elite_fraction=0.0)
    with pytest.raises(ValueError, match="aggregation"):
        opt.log_likelihood(jnp.zeros((2, 2)), opt.proportional(), aggregation="bogus")


def _np_log(values):
    with np.errstate(divide="ignore"):
        return np.log(values)


def test_proportional_matches_table_1():
    # f(r) = (r - r_min) / (r_max - r_min) with r = -cost; non-finite costs get 0.
    costs = jnp.array([3.0, 1.0, jnp.inf, 2.0, 5.0, jnp.nan, 0.5])
    got = np.asarray(opt.proportional()(opt.sanitize(costs)), np.float64)
    c = np.array([3.0, 1.0, 2.0, 5.0, 0.5])
    expected = _np_log((c.max() - c) / (c.max() - c.min()))
    finite = [0, 1, 3, 4, 6]
    np.testing.assert_allclose(got[finite], expected, atol=1e-6)
    assert got[2] == -np.inf and got[5] == -np.inf and got[4] == -np.inf
    # All costs equal: every weight is 1 (log 0).
    np.testing.assert_array_equal(opt.proportional()(jnp.full((4,), 2.5)), np.zeros(4))
    # A span below 1 is divided by too (no threshold at 1).
    small = np.array([0.1, 0.3, 0.2, 0.15])
    got = np.asarray(opt.proportional()(jnp.asarray(small)), np.float64)
    expected = _np_log((small.max() - small) / (small.max() - small.min()))
    np.testing.assert_allclose(got, expected, atol=1e-6)


def test_exponential_raw_is_minus_cost_over_lambda():
    costs = jnp.array([4.0, 1.0, 2.5, jnp.inf])
    got = np.asarray(opt.exponential(temperature=0.5, normalize=False)(costs))
    np.testing.assert_allclose(
        got[:3], -(np.array([4.0, 1.0, 2.5]) - 1.0) / 0.5, rtol=1e-6
    )
    assert got[3] == -np.inf
    # Normalised, all equal: the span falls back to 1, so every log f is 0.
    np.testing.assert_array_equal(opt.exponential()(jnp.full((3,), 7.0)), np.zeros(3))


@pytest.mark.parametrize(
    "size, fraction, expected",
    [(10, 0.25, 2), (10, 0.26, 3), (7, 0.01, 1), (8, 1.0, 8)],
)
def test_elite_fraction_rounds_to_at_least_one(size, fraction, expected):
    costs = jnp.arange(size, dtype=jnp.float32)[::-1]
    log_f = np.asarray(opt.elites(elite_fraction=fraction)(costs))
    chosen = np.flatnonzero(log_f == 0.0)
    assert sorted(chosen.tolist()) == list(range(size - expected, size))
    assert np.all(log_f[np.isfinite(log_f) == False] == -np.inf)  # noqa: E712


def test_elites_keep_their_shape_and_skip_nonfinite():
    costs = jnp.array([[1.0, jnp.inf], [0.5, 3.0]])
    log_f = np.asarray(opt.elites(num_elites=3)(costs))
    assert log_f.shape == (2, 2)
    # Three elites requested but one cost is infinite: it never counts as an elite.
    np.testing.assert_array_equal(log_f, [[0.0, -np.inf], [0.0, 0.0]])


@pytest.mark.parametrize("num_parents", [None, 3, 8])
def test_rank_weights_by_rank(num_parents):
    costs = jnp.array([7.0, 0.0, 5.0, 1.0, 6.0, 2.0, 4.0, 3.0])
    mu = 4 if num_parents is None else num_parents
    raw = np.array([max(math.log(4.5) - math.log(i), 1e-12) for i in range(1, mu + 1)])
    by_rank = np.concatenate([raw / raw.sum(), np.zeros(8 - mu)])
    got = np.exp(
        np.asarray(opt.rank_weights(num_parents=num_parents)(costs), np.float64)
    )
    np.testing.assert_allclose(
        got[np.argsort(np.asarray(costs))], by_rank, rtol=1e-5, atol=1e-12
    )
    with pytest.raises(ValueError, match="num_parents"):
        opt.cmaes_weights(8, 9)
    with pytest.raises(ValueError, match="num_parents"):
        opt.cmaes_weights(8, 0)


def test_rank_weights_skip_nonfinite_and_keep_shape():
    costs = jnp.array([[2.0, jnp.inf], [1.0, 3.0]])
    log_f = np.asarray(opt.rank_weights(num_parents=3)(costs))
    assert log_f.shape == (2, 2) and log_f[0, 1] == -np.inf
    assert np.all(np.isfinite(log_f[[0, 1, 1], [0, 0, 1]]))


def test_mean_likelihood_is_log_mean_of_f():
    costs = jnp.array([[1.0, 3.0, 2.0], [0.0, 0.5, 4.0]])

    def f(c):
        return -2.0 * c

    got = np.asarray(opt.log_likelihood(costs, f, aggregation="mean_likelihood"))
    c = np.asarray(costs, np.float64)
    np.testing.assert_allclose(
        got, np.log(np.mean(np.exp(-2.0 * c), axis=1)), rtol=1e-6
    )
    got_prime = np.asarray(opt.log_likelihood(costs, f))
    np.testing.assert_allclose(got_prime, -2.0 * c.mean(axis=1), rtol=1e-6)


def test_minmax_and_entropy_bonus_closed_form():
    values = jnp.array([3.0, -1.0, 0.0, 7.0])
    np.testing.assert_allclose(
        opt.minmax(values), (np.array([3.0, -1.0, 0.0, 7.0]) + 1) / 8, rtol=1e-6
    )
    np.testing.assert_array_equal(opt.minmax(jnp.full((3,), 2.0)), np.zeros(3))
    # A span below 1 is scaled the same way (the -log q values of a sharp q can be
    # that close).
    small = jnp.array([0.2, 0.05, 0.3])
    np.testing.assert_allclose(opt.minmax(small), [0.6, 0.0, 1.0], rtol=1e-5)
    np.testing.assert_allclose(
        opt.entropy_bonus(values, 2.0),
        2.0 * (np.array([3.0, -1.0, 0.0, 7.0]) + 1) / 8,
        rtol=1e-6,
    )


def test_normalize_and_ess_values():
    log_lik = jnp.array([0.0, math.log(3.0), -jnp.inf])
    np.testing.assert_allclose(
        np.exp(opt.normalize(log_lik)), [0.25, 0.75, 0.0], atol=1e-7
    )
    # ESS = 1 / sum w^2 = 1 / (1/16 + 9/16) = 1.6.
    assert float(opt.effective_sample_size(opt.normalize(log_lik))) == pytest.approx(
        1.6, rel=1e-5
    )
