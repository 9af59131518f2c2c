import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc.distributions import MixtureParams, em_step, gaussian, mixture
from vimpc.distributions.gaussian import GaussianParams

H, NU = 4, 2


def numpy_weighted_em(log_pi, means, stds, a, w):
    """Eq. (29)-(33) written directly in float64 NumPy, component by component."""
    m_count, k_count = means.shape[0], a.shape[0]
    flat = a.reshape(k_count, -1)
    dens = np.zeros((m_count, k_count))
    for m in range(m_count):
        mu, sd = means[m].reshape(-1), stds[m].reshape(-1)
        log_n = (
            -0.5 * (((flat - mu) / sd) ** 2).sum(1)
            - np.log(sd).sum()
            - 0.5 * mu.size * np.log(2 * np.pi)
        )
        dens[m] = np.exp(log_pi[m] + log_n)
    eta = dens / dens.sum(0, keepdims=True)
    n_m = (eta * w[None]).sum(1)
    new_means, new_vars = [], []
    for m in range(m_count):
        omega = eta[m] * w / n_m[m]
        mu = (omega[:, None] * flat).sum(0)
        var = (omega[:, None] * (flat - mu) ** 2).sum(0)
        new_means.append(mu.reshape(H, NU))
        new_vars.append(var.reshape(H, NU))
    return np.log(n_m / n_m.sum()), np.stack(new_means), np.stack(new_vars)


def test_em_step_matches_numpy(key):
    k1, k2, k3, k4 = jax.random.split(key, 4)
    means = jax.random.normal(k1, (3, H, NU)) * 0.3
    stds = 0.5 + 0.2 * jax.random.uniform(k2, (3, H, NU))
    log_pi = jnp.log(jnp.array([0.5, 0.3, 0.2]))
    params = MixtureParams(log_pi, means, stds)
    a = jax.random.normal(k3, (64, H, NU)) * 0.6
    log_w = jax.nn.log_softmax(jax.random.normal(k4, (64,)))
    got = em_step(params, a, log_w)
    want = numpy_weighted_em(
        *(np.asarray(x, np.float64) for x in (log_pi, means, stds, a, jnp.exp(log_w)))
    )
    # float32 against float64: relative 1e-4 on O(1) quantities.
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(np.asarray(g), w, rtol=1e-3, atol=1e-4)


def test_dead_component_keeps_parameters(key):
    means = jnp.stack([jnp.zeros((H, NU)), jnp.full((H, NU), 50.0)])
    params = MixtureParams(jnp.array([0.0, -jnp.inf]), means, jnp.full((2, H, NU), 0.1))
    a = jax.random.normal(key, (16, H, NU)) * 0.1
    log_pi, new_means, var = em_step(params, a, jnp.full((16,), -np.log(16.0)))
    assert float(log_pi[1]) == -np.inf and float(log_pi[0]) == pytest.approx(
        0.0, abs=1e-6
    )
    np.testing.assert_allclose(new_means[1], means[1])
    assert np.all(np.isfinite(np.asarray(new_means))) and np.all(
        np.isfinite(np.asarray(var))
    )


def test_one_component_equals_gaussian(key):
    g = gaussian(horizon=H, action_dim=NU, init_std=0.4, smoothing=0.2)
    m = mixture(horizon=H, action_dim=NU, num_components=1, init_std=0.4, smoothing=0.2)
    k1, k2, k3 = jax.random.split(key, 3)
    gp, mp = g.init(k1), m.init(k1)
    noise = jax.random.normal(k2, (32, H, NU))
    a_g, a_m = g.sample(k3, gp, noise), m.sample(k3, mp, noise)
    np.testing.assert_allclose(a_g, a_m)
    log_w = jax.nn.log_softmax(-jnp.sum(a_g**2, axis=(1, 2)))
    gp2, mp2 = g.update(gp, a_g, log_w), m.update(mp, a_m, log_w)
    np.testing.assert_allclose(gp2.mean, mp2.means[0], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(gp2.std, mp2.stds[0], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(g.log_prob(gp, a_g), m.log_prob(mp, a_g), rtol=1e-5)


def test_mixture_shift_resets_sigma_and_pi(key):
    m = mixture(horizon=H, action_dim=NU, num_components=3, init_std=0.5)
    params = m.init(key)
    moved = MixtureParams(
        jnp.log(jnp.array([0.7, 0.2, 0.1])), params.means + 0.1, params.stds * 0.1
    )
    shifted = m.shift(moved, 1)
    np.testing.assert_allclose(jnp.exp(shifted.log_pi), np.full(3, 1 / 3), rtol=1e-6)
    np.testing.assert_allclose(shifted.stds, 0.5)
    np.testing.assert_allclose(shifted.means[:, :-1], moved.means[:, 1:])
    np.testing.assert_allclose(shifted.means[:, -1], moved.means[:, -1])
    assert m.shift(moved, 0) is moved


def test_mixture_random_init_is_independent(key):
    m = mixture(horizon=H, action_dim=NU, num_components=4)
    params = m.init(key)
    assert len({tuple(np.asarray(x[0]).round(6)) for x in params.means}) == 4
    assert np.all(np.abs(np.asarray(params.means)) <= 1.0)


def test_gaussian_update_moments_and_smoothing(key):
    k1, k2 = jax.random.split(key)
    a = jax.random.normal(k1, (40, H, NU))
    log_w = jax.nn.log_softmax(jax.random.normal(k2, (40,)))
    w = np.exp(np.asarray(log_w, np.float64))[:, None, None]
    an = np.asarray(a, np.float64)
    mu = (w * an).sum(0)
    var = (w * (an - mu) ** 2).sum(0)
    g = gaussian(horizon=H, action_dim=NU, init_std=1.0, std_min=0.0)
    p = g.update(g.init(key), a, log_w)
    np.testing.assert_allclose(p.mean, mu, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(p.std, np.sqrt(var), rtol=1e-4, atol=1e-5)
    frozen = gaussian(horizon=H, action_dim=NU, init_std=1.0, smoothing=1.0)
    p0 = frozen.init(key)
    p1 = frozen.update(p0, a, log_w)
    np.testing.assert_allclose(p1.mean, p0.mean)
    np.testing.assert_allclose(p1.std, p0.std)


def test_gaussian_shift_fills():
    g = gaussian(horizon=H, action_dim=NU, init_std=0.5, fill="last")
    p = GaussianParams(
        jnp.arange(H * NU, dtype=jnp.float32).reshape(H, NU), jnp.full((H, NU), 0.1)
    )
    s = g.shift(p, 1)
    np.testing.assert_allclose(s.mean[:-1], p.mean[1:])
    np.testing.assert_allclose(s.mean[-1], p.mean[-1])
    # Alg. 2, l. 12: the whole spread is reset at each MPC step by default.
    np.testing.assert_allclose(s.std, 0.5)
    # reset_std=False resets only the filled step and carries the others.
    kept = gaussian(horizon=H, action_dim=NU, init_std=0.5, reset_std=False)
    s = kept.shift(p, 1)
    np.testing.assert_allclose(s.std[-1], 0.5)
    np.testing.assert_allclose(s.std[:-1], 0.1)
    # No step, no change.
    same = g.shift(p, 0)
    np.testing.assert_array_equal(same.std, p.std)
    init_fill = gaussian(horizon=H, action_dim=NU, fill="init").shift(p, H)
    np.testing.assert_allclose(init_fill.mean, 0.0)


def test_bad_distribution_arguments():
    with pytest.raises(ValueError, match="num_components"):
        mixture(horizon=H, action_dim=NU, num_components=0)
    with pytest.raises(ValueError, match="init_std"):
        gaussian(horizon=H, action_dim=NU, init_std=0.0)
    with pytest.raises(ValueError, match="fill"):
        gaussian(horizon=H, action_dim=NU, fill="zeros")


@pytest.mark.parametrize("dtype", [jnp.float16, jnp.bfloat16])
def test_gaussian_and_mixture_keep_the_nominals_dtype(dtype):
    nominal = jnp.full((4, 2), 0.25, dtype)
    g = gaussian(horizon=4, action_dim=2).init(jax.random.key(0), nominal)
    assert g.mean.dtype == dtype and g.std.dtype == dtype
    m = mixture(horizon=4, action_dim=2, num_components=3).init(
        jax.random.key(0), nominal
    )
    assert m.means.dtype == dtype and m.stds.dtype == dtype and m.log_pi.dtype == dtype


def test_mixture_shift_fill_init_uses_init_mean(key):
    m = mixture(horizon=H, action_dim=NU, num_components=2, fill="init", init_mean=0.3)
    params = m.init(key)
    shifted = m.shift(params, 2)
    np.testing.assert_allclose(shifted.means[:, :-2], params.means[:, 2:])
    np.testing.assert_allclose(shifted.means[:, -2:], 0.3)


def test_mixture_heading_init_is_one_constant_control_per_component(key):
    m = mixture(horizon=H, action_dim=NU, num_components=4, random_init="heading")
    means = np.asarray(m.init(key).means)
    assert means.shape == (4, H, NU)
    # Constant over time, different across components, inside the control box.
    np.testing.assert_array_equal(means, np.broadcast_to(means[:, :1], means.shape))
    assert np.ptp(means[:, 0, 0]) > 0.1
    assert np.all(np.abs(means) <= 1.0)


def test_gaussian_has_one_component(key):
    g = gaussian(horizon=H, action_dim=NU)
    params = g.init(key)
    np.testing.assert_array_equal(g.component_weights(params), np.ones(1))
    np.testing.assert_array_equal(g.component_means(params), params.mean[None])
    assert g.num_components == 1


def test_min_weight_keeps_a_starved_component_where_it_was(key):
    # Component 1 sits far from every sample (log eta about -144 for each), so eq.
    # (30) gives it N_m ~ e^-144: without min_weight its omega still normalises to
    # 1 and pulls its mean onto the samples; with min_weight it is empty and stays.
    means = jnp.stack([jnp.zeros((H, NU)), jnp.full((H, NU), 3.0)])
    params = MixtureParams(
        jnp.log(jnp.array([0.5, 0.5])), means, jnp.full((2, H, NU), 0.5)
    )
    a = jax.random.normal(key, (32, H, NU)) * 0.5
    log_w = jax.nn.log_softmax(-jnp.sum(a**2, axis=(1, 2)))
    pi0, moved, var0 = em_step(params, a, log_w)
    assert float(pi0[1]) < -100.0
    assert float(jnp.max(moved[1])) < 2.0  # jumped onto the samples
    pi1, kept, var1 = em_step(params, a, log_w, min_weight=1e-30)
    np.testing.assert_allclose(kept[1], means[1])
    np.testing.assert_allclose(var1[1], 0.25)
    assert float(pi1[1]) == -np.inf and float(pi1[0]) == pytest.approx(0.0, abs=1e-6)
    # The component that keeps its mass is updated exactly as without the option.
    np.testing.assert_allclose(kept[0], moved[0], rtol=1e-6)
    np.testing.assert_allclose(var1[0], var0[0], rtol=1e-6)


def test_min_weight_renormalises_the_components_left(key):
    # Three components with N_m near 0.5, 0.3, 0.2 (each sample drawn at one
    # component's mean); min_weight 0.25 empties the third, and the two left share
    # the whole mass in the ratio of their N_m (eq. 33 over the survivors).
    means = jnp.stack([jnp.full((H, NU), c) for c in (-2.0, 0.0, 2.0)])
    params = MixtureParams(
        jnp.log(jnp.array([1 / 3, 1 / 3, 1 / 3])), means, jnp.full((3, H, NU), 0.1)
    )
    counts = (5, 3, 2)
    a = jnp.concatenate(
        [
            means[m][None] + 0.01 * jax.random.normal(k, (n, H, NU))
            for m, (n, k) in enumerate(
                zip(counts, jax.random.split(key, 3), strict=True)
            )
        ]
    )
    log_w = jnp.full((10,), -np.log(10.0))
    pi_all, _, _ = em_step(params, a, log_w)
    np.testing.assert_allclose(np.exp(pi_all), [0.5, 0.3, 0.2], atol=1e-5)
    pi, _, _ = em_step(params, a, log_w, min_weight=0.25)
    assert float(pi[2]) == -np.inf
    np.testing.assert_allclose(np.exp(pi[:2]), [0.625, 0.375], atol=1e-5)


def test_default_mixture_is_the_papers_five_components():
    # PaETS is VIMPC('CEM', 'GMM(M=5)', True) (Okada & Taniguchi, sec. 5; fig. 6:
    # M = 5 performed best).
    assert mixture(horizon=H, action_dim=NU).num_components == 5


def test_default_update_is_one_plain_em_step(key):
    # The defaults are the paper's rule (eq. 29-33): no smoothing (0.0), no weight
    # floor (min_weight 0.0), the spread init_std 0.5 and a std floor of 1e-3.
    m = mixture(horizon=H, action_dim=NU, num_components=3)
    params = m.init(key)
    np.testing.assert_array_equal(params.stds, np.full((3, H, NU), 0.5, np.float32))
    a = jax.random.uniform(jax.random.split(key)[1], (40, H, NU), minval=-1, maxval=1)
    log_w = jax.nn.log_softmax(-jnp.sum(a**2, axis=(1, 2)))
    new = m.update(params, a, log_w)
    log_pi, means, var = em_step(params, a, log_w)
    np.testing.assert_allclose(new.log_pi, log_pi, rtol=1e-6)
    np.testing.assert_allclose(new.means, means, rtol=1e-6)
    np.testing.assert_allclose(new.stds, np.maximum(np.sqrt(var), 1e-3), rtol=1e-6)


def test_update_passes_min_weight_to_the_em_step(key):
    m = mixture(horizon=H, action_dim=NU, num_components=3, min_weight=0.25)
    params = m.init(key)
    a = jax.random.uniform(jax.random.split(key)[1], (40, H, NU), minval=-1, maxval=1)
    log_w = jax.nn.log_softmax(-3.0 * jnp.sum(a**2, axis=(1, 2)))
    want = em_step(params, a, log_w, min_weight=0.25)[0]
    np.testing.assert_allclose(m.update(params, a, log_w).log_pi, want, rtol=1e-6)
    assert not np.allclose(np.asarray(want), np.asarray(em_step(params, a, log_w)[0]))


@pytest.mark.parametrize("num_components", [2, 3])
def test_random_init_means_spread_by_init_std_inside_the_bounds(key, num_components):
    # Two or more components start apart (white noise of std init_std around the
    # constant control), clipped to [-1, 1].
    small = mixture(
        horizon=64, action_dim=2, num_components=num_components, init_std=0.2
    ).init(key)
    assert not np.allclose(small.means[0], small.means[1])
    assert 0.17 < float(jnp.std(small.means)) < 0.23
    wide = mixture(
        horizon=64, action_dim=2, num_components=num_components, init_std=2.0
    ).init(key)
    assert float(jnp.min(wide.means)) == -1.0 and float(jnp.max(wide.means)) == 1.0


def test_sample_selection_draws_the_executed_component_by_weight():
    # selection="sample" executes the mean of a component drawn from pi with the
    # key it is given; "heaviest" always the argmax. pi = (0.4, 0.3, 0.2, 0.1) over
    # four distinct means, so the two differ on most keys.
    num, horizon, nu = 4, 3, 2
    log_pi = jnp.log(jnp.asarray([0.4, 0.3, 0.2, 0.1], jnp.float32))
    means = jnp.arange(num * horizon * nu, dtype=jnp.float32).reshape(num, horizon, nu)
    params = MixtureParams(log_pi, 0.01 * means, jnp.full((num, horizon, nu), 0.1))
    sample = mixture(
        horizon=horizon, action_dim=nu, num_components=num, selection="sample"
    )
    heaviest = mixture(
        horizon=horizon, action_dim=nu, num_components=num, selection="heaviest"
    )
    chosen = []
    for seed in range(40):
        key = jax.random.key(seed)
        got = np.asarray(sample.mean(key, params))
        index = int(jax.random.categorical(key, log_pi))
        np.testing.assert_array_equal(got, np.asarray(params.means[index]))
        np.testing.assert_array_equal(
            np.asarray(heaviest.mean(key, params)), np.asarray(params.means[0])
        )
        chosen.append(index)
    counts = np.bincount(chosen, minlength=num)
    assert np.all(counts > 0) and counts[0] < 40


def test_gaussian_log_prob_is_the_normalised_density_and_default_std_is_half():
    # log N(a; mu, diag(std^2)) summed over the H x nu entries, with its 2 pi
    # constant, written with NumPy's own operations per entry.
    horizon, nu = 3, 2
    dist = gaussian(horizon=horizon, action_dim=nu)
    params = dist.init(jax.random.key(0), None)
    np.testing.assert_array_equal(np.asarray(params.std), np.full((horizon, nu), 0.5))
    mean = np.asarray(jax.random.normal(jax.random.key(1), (horizon, nu)))
    std = np.asarray(jax.random.uniform(jax.random.key(2), (horizon, nu), minval=0.2))
    controls = np.asarray(jax.random.normal(jax.random.key(3), (4, horizon, nu)))
    params = GaussianParams(jnp.asarray(mean), jnp.asarray(std))
    got = np.asarray(dist.log_prob(params, jnp.asarray(controls)))
    x, m, s = (np.asarray(a, np.float64) for a in (controls, mean, std))
    entries = -0.5 * ((x - m) / s) ** 2 - np.log(s) - 0.5 * np.log(2 * np.pi)
    np.testing.assert_allclose(got, entries.sum(axis=(1, 2)), rtol=1e-5)


@pytest.mark.parametrize("factory", [gaussian, mixture])
def test_argument_bounds_are_inclusive_where_documented(factory):
    # check_common's bounds, at their edges: H = nu = 1 and std_min = init_std and
    # smoothing = 1 are valid; init_std = 0 and smoothing above 1 are not.
    dist = factory(horizon=1, action_dim=1, init_std=0.3, std_min=0.3, smoothing=1.0)
    params = dist.init(jax.random.key(0), None)
    controls = dist.sample(jax.random.key(1), params, jnp.zeros((4, 1, 1)))
    assert controls.shape == (4, 1, 1)
    with pytest.raises(ValueError, match="init_std must be > 0, got 0"):
        factory(horizon=3, action_dim=2, init_std=0.0, std_min=0.0)
    with pytest.raises(ValueError, match=r"smoothing must be in \[0, 1\], got 1.5"):
        factory(horizon=3, action_dim=2, smoothing=1.5)


def test_gaussian_shift_fills_with_init_mean_and_keeps_the_spread_without_reset():
    horizon, nu = 4, 2
    mean = jnp.arange(horizon * nu, dtype=jnp.float32).reshape(horizon, nu) / 10
    std = jnp.full((horizon, nu), 0.05).at[0].set(0.07)
    params = GaussianParams(mean, std)
    filled = gaussian(horizon=horizon, action_dim=nu, fill="init", init_mean=0.3)
    shifted = filled.shift(params, 1)
    np.testing.assert_allclose(shifted.mean[:-1], mean[1:])
    np.testing.assert_allclose(shifted.mean[-1], [0.3, 0.3])
    np.testing.assert_allclose(shifted.std, 0.5)  # reset to init_std (alg. 2, l. 12)
    keep = gaussian(horizon=horizon, action_dim=nu, init_std=0.4, reset_std=False)
    kept = keep.shift(params, 1)
    np.testing.assert_allclose(kept.mean[:-1], mean[1:])
    np.testing.assert_allclose(kept.mean[-1], mean[-1])  # fill="last"
    np.testing.assert_allclose(kept.std[:-1], std[1:])
    np.testing.assert_allclose(kept.std[-1], [0.4, 0.4])  # the filled step: init_std
