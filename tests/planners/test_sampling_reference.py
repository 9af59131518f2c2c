"""VI-MPC iterations against independent NumPy float64 references.

* PaETS (Okada & Taniguchi 2019): one iteration with kappa > 0 inside the planner:
  the component allocation of the samples, CEM elites, the normalised entropy bonus
  of eq. (35)-(36) under the mixture density, and weighted EM, eq. (29)-(33), written
  with explicit loops over components and samples.
* The mixture's per-component sample counts (systematic and categorical).
* MPPI with ``update_std=True`` (eq. 4 with the variance), the default MPPI as one EM
  step of a Gaussian followed by the reset of Sigma (alg. 2, l. 12), ``include_nominal``
  and the mixture ``selection`` options.

Only the random numbers come from JAX, along the key path that ``plan`` documents.
"""

import math
import re

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc.distributions import mixture
from vimpc.distributions.mixture import MixtureParams
from vimpc.noise import normal as base_normal
from vimpc.planners import presets
from vimpc.planners.sampling import SamplingState

H, NU, M, N = 4, 2, 3, 60
rng = np.random.default_rng(7)
TARGET = rng.uniform(-0.5, 0.5, (H, NU))


class Quad(eqx.Module):
    """Cost ``||U - target||^2`` per sequence (P = 1), an empty pytree."""

    def evaluate(self, key, controls):
        del key
        target = jnp.asarray(TARGET, controls.dtype)
        return jnp.sum((controls - target[None]) ** 2, axis=(1, 2))[:, None]


def np_cost(controls):
    return np.sum((controls - TARGET[None]) ** 2, axis=(1, 2))


def _standard():
    # The VI-MPC planners run under standard promotion rules (as elsewhere in tests).
    return jax.numpy_rank_promotion("allow"), jax.numpy_dtype_promotion("standard")


def iteration_keys(key):
    """``(key_sample, key_assign, key_eval, key_mean)`` of the first iteration."""
    _, key_iter = jax.random.split(key)
    return jax.random.split(key_iter, 4)


def np_lse(values, axis=None):
    top = np.max(values, axis=axis, keepdims=True)
    out = top + np.log(np.sum(np.exp(values - top), axis=axis, keepdims=True))
    return np.squeeze(out, axis=axis) if axis is not None else out.item()


def np_diag_log_normal(a, mean, std):
    return float(
        np.sum(
            -0.5 * ((a - mean) / std) ** 2 - np.log(std) - 0.5 * math.log(2 * math.pi)
        )
    )


def np_systematic_components(offset, log_pi, num):
    """Component of each sample: the inverse CDF of pi at ``(k + offset) / num``."""
    cdf = np.cumsum(np.exp(log_pi))
    comps = []
    for k in range(num):
        u = (k + offset) / num
        m = 0
        while m < len(cdf) - 1 and cdf[m] < u:
            m += 1
        comps.append(m)
    return np.array(comps)


def _mixture_params():
    means = rng.uniform(-0.6, 0.6, (M, H, NU))
    stds = rng.uniform(0.2, 0.5, (M, H, NU))
    log_pi = np.log(np.array([0.5, 0.3, 0.2]))
    return log_pi, means, stds


def np_paets_iteration(
    key, log_pi, means, stds, *, kappa, num_elites, smoothing, std_min,
    stratified=False,
):
    key_sample, key_assign, _, _ = iteration_keys(key)
    noise = np.asarray(base_normal(key_sample, (N, H, NU)), np.float64)
    if stratified:
        # N / M samples per component in blocks, whatever pi.
        comps = np.repeat(np.arange(M), N // M)
    else:
        offset = float(jax.random.uniform(key_assign, ()))
        comps = np_systematic_components(offset, log_pi, N)
    controls = np.clip(means[comps] + stds[comps] * noise, -1.0, 1.0)
    costs = np_cost(controls)
    # CEM elites: the num_elites lowest costs get log f = 0 (per component's block
    # when stratified).
    elite = np.zeros(N, bool)
    if stratified:
        for m in range(M):
            block = np.flatnonzero(comps == m)
            elite[block[np.argsort(costs[block])[:num_elites]]] = True
    else:
        elite[np.argsort(costs)[:num_elites]] = True
    log_f = np.where(elite, 0.0, -np.inf)
    # Eq. (35)-(36): kappa times -log q min-max normalised over the samples.
    joint = np.array(
        [
            [
                log_pi[m] + np_diag_log_normal(controls[k], means[m], stds[m])
                for k in range(N)
            ]
            for m in range(M)
        ]
    )  # [M, N]
    neg_log_q = -np_lse(joint, axis=0)
    bonus = kappa * (neg_log_q - neg_log_q.min()) / (neg_log_q.max() - neg_log_q.min())
    log_lik = log_f + bonus
    log_w = log_lik - np_lse(log_lik)
    w = np.exp(log_w)
    # Weighted EM: responsibilities eta, N_m, then the weighted moments.
    eta = np.exp(joint - np_lse(joint, axis=0)[None])
    new_log_pi = np.zeros(M)
    new_means = np.zeros_like(means)
    new_var = np.zeros_like(stds)
    n_m = np.array([np.sum(eta[m] * w) for m in range(M)])
    for m in range(M):
        omega = eta[m] * w / n_m[m]
        new_means[m] = np.einsum("k,khu->hu", omega, controls)
        new_var[m] = np.einsum("k,khu->hu", omega, (controls - new_means[m]) ** 2)
        new_log_pi[m] = math.log(n_m[m] / n_m.sum())
    new_means = smoothing * means + (1 - smoothing) * new_means
    new_std = np.maximum(
        np.sqrt(smoothing * stds**2 + (1 - smoothing) * new_var), std_min
    )
    return dict(
        controls=controls,
        comps=comps,
        log_w=log_w,
        log_pi=new_log_pi,
        means=new_means,
        stds=new_std,
        bonus=bonus,
    )


def _paets(kappa, smoothing=0.1, num_elites=12, **kw):
    return presets.paets(
        horizon=H,
        action_dim=NU,
        num_samples=N,
        num_iterations=1,
        num_components=M,
        kappa=kappa,
        smoothing=smoothing,
        num_elites=num_elites,
        std_min=1e-3,
        **kw,
    )


def _mixture_state(log_pi, means, stds):
    params = MixtureParams(
        jnp.asarray(log_pi, jnp.float32),
        jnp.asarray(means, jnp.float32),
        jnp.asarray(stds, jnp.float32),
    )
    return SamplingState(dist=params, step=jnp.zeros((), jnp.int32))


# kappa = 1 too: a planner that skipped the bonus at any one value would pass 0 and 2.
@pytest.mark.parametrize("kappa", [0.0, 1.0, 2.0])
def test_paets_iteration_with_entropy_bonus_matches_numpy(kappa):
    log_pi, means, stds = _mixture_params()
    key = jax.random.key(13)
    planner = _paets(kappa)
    r1, r2 = _standard()
    with r1, r2:
        controls, state, info = jax.jit(planner.plan)(
            key, _mixture_state(log_pi, means, stds), Quad()
        )
    ref = np_paets_iteration(
        key,
        log_pi,
        means,
        stds,
        kappa=kappa,
        num_elites=12,
        smoothing=0.1,
        std_min=1e-3,
    )
    if kappa > 0:
        # The bonus spreads the elites' weights: not one of them keeps 1/12 (the
        # spread grows with kappa: 0.04-0.07 at 1 and 2 here).
        elite_w = np.exp(ref["log_w"][np.isfinite(ref["log_w"])])
        assert np.ptp(elite_w) > 0.02 * kappa
    # float32 against float64: log-weights of 12 elites to 1e-4 (the bonus is up to
    # e^2), EM moments of 60 samples to 1e-5.
    np.testing.assert_allclose(
        np.exp(info.log_weights), np.exp(ref["log_w"]), atol=1e-5
    )
    np.testing.assert_allclose(state.dist.log_pi, ref["log_pi"], atol=1e-4)
    np.testing.assert_allclose(state.dist.means, ref["means"], atol=1e-5)
    np.testing.assert_allclose(state.dist.stds, ref["stds"], atol=1e-5)
    heaviest = int(np.argmax(ref["log_pi"]))
    np.testing.assert_allclose(
        controls, np.clip(ref["means"][heaviest], -1, 1), atol=1e-5
    )
    np.testing.assert_allclose(info.costs, np_cost(ref["controls"]), rtol=1e-5)


@pytest.mark.parametrize("kappa", [0.0, 1.0])
def test_paets_stratified_iteration_matches_numpy(kappa):
    """``component_sampling="stratified"``: N / M samples per component whatever
    pi, each component's own elites, then eq. (29)-(33) as before."""
    log_pi, means, stds = _mixture_params()
    key = jax.random.key(13)
    # 20 samples per component, 4 elites in each block.
    planner = _paets(
        kappa, smoothing=0.0, num_elites=4, component_sampling="stratified"
    )
    r1, r2 = _standard()
    with r1, r2:
        _, state, info = jax.jit(planner.plan)(
            key, _mixture_state(log_pi, means, stds), Quad()
        )
    ref = np_paets_iteration(
        key, log_pi, means, stds, kappa=kappa, num_elites=4, smoothing=0.0,
        std_min=1e-3, stratified=True,
    )
    np.testing.assert_allclose(info.costs, np_cost(ref["controls"]), rtol=1e-5)
    elite = np.isfinite(np.asarray(info.log_weights)).reshape(M, N // M)
    np.testing.assert_array_equal(elite.sum(axis=1), [4, 4, 4])
    np.testing.assert_allclose(
        np.exp(info.log_weights), np.exp(ref["log_w"]), atol=1e-5
    )
    np.testing.assert_allclose(state.dist.log_pi, ref["log_pi"], atol=1e-4)
    np.testing.assert_allclose(state.dist.means, ref["means"], atol=1e-5)
    np.testing.assert_allclose(state.dist.stds, ref["stds"], atol=1e-5)


def test_stratified_best_component_evaluates_each_mean_in_its_block():
    """With ``selection="best"`` the means take the first sample of each block,
    and the executed sequence is the updated mean of the cheapest of them."""
    log_pi, means, stds = _mixture_params()
    planner = _paets(
        0.0, num_elites=4, component_sampling="stratified", selection="best"
    )
    r1, r2 = _standard()
    with r1, r2:
        controls, state, info = jax.jit(planner.plan)(
            jax.random.key(3), _mixture_state(log_pi, means, stds), Quad()
        )
    slots = np.arange(M) * (N // M)
    mean_costs = np_cost(np.clip(means, -1, 1))
    np.testing.assert_allclose(np.asarray(info.costs)[slots], mean_costs, rtol=1e-5)
    best = int(np.argmin(mean_costs))
    np.testing.assert_allclose(
        controls, np.clip(state.dist.means[best], -1, 1), atol=1e-6
    )


def test_stratified_needs_a_multiple_of_the_components():
    with pytest.raises(ValueError, match="multiple of the 3 components, got 61"):
        presets.paets(
            horizon=H,
            action_dim=NU,
            num_samples=61,
            num_components=M,
            component_sampling="stratified",
        )


def test_entropy_bonus_favours_improbable_elites():
    """kappa > 0 raises the weight of the elites that q found least probable."""
    log_pi, means, stds = _mixture_params()
    key = jax.random.key(13)
    ref = np_paets_iteration(
        key, log_pi, means, stds, kappa=2.0, num_elites=12, smoothing=0.0, std_min=1e-3
    )
    planner = _paets(2.0, smoothing=0.0)
    r1, r2 = _standard()
    with r1, r2:
        _, _, info = jax.jit(planner.plan)(
            key, _mixture_state(log_pi, means, stds), Quad()
        )
    w = np.exp(np.asarray(info.log_weights, np.float64))
    elite = np.isfinite(ref["log_w"])
    # Among the elites, the weight grows with the bonus (rank correlation 1).
    order = np.argsort(ref["bonus"][elite])
    assert np.all(np.diff(w[elite][order]) > -1e-7)
    assert w[elite][order][-1] > 2.0 * w[elite][order][0]


@pytest.mark.parametrize("num", [7, 10, 60])
def test_systematic_component_counts_follow_pi(num):
    log_pi, means, stds = _mixture_params()
    # Components told apart by their means: zero noise returns the component's mean.
    means = np.stack([np.full((H, NU), v) for v in (-0.6, 0.0, 0.6)])
    dist = mixture(horizon=H, action_dim=NU, num_components=M)
    params = MixtureParams(
        jnp.asarray(log_pi, jnp.float32),
        jnp.asarray(means, jnp.float32),
        jnp.asarray(stds, jnp.float32),
    )
    for seed in range(5):
        key = jax.random.key(seed)
        out = np.asarray(dist.sample(key, params, jnp.zeros((num, H, NU))))
        comps = np.rint(out[:, 0, 0] / 0.6).astype(int) + 1
        offset = float(jax.random.uniform(key, ()))
        np.testing.assert_array_equal(
            comps, np_systematic_components(offset, log_pi, num)
        )
        counts = np.bincount(comps, minlength=M)
        # Systematic allocation: each count is N pi_m rounded down or up.
        expected = num * np.exp(log_pi)
        assert np.all(np.abs(counts - expected) < 1.0), (counts, expected)


def test_categorical_component_counts_are_multinomial():
    log_pi, _, stds = _mixture_params()
    means = np.stack([np.full((H, NU), v) for v in (-0.6, 0.0, 0.6)])
    dist = mixture(
        horizon=H, action_dim=NU, num_components=M, component_sampling="categorical"
    )
    params = MixtureParams(
        jnp.asarray(log_pi, jnp.float32),
        jnp.asarray(means, jnp.float32),
        jnp.asarray(stds, jnp.float32),
    )
    num, draws = 50, 200
    counts = []
    for seed in range(draws):
        out = np.asarray(
            dist.sample(jax.random.key(seed), params, jnp.zeros((num, H, NU)))
        )
        counts.append(
            np.bincount(np.rint(out[:, 0, 0] / 0.6).astype(int) + 1, minlength=M)
        )
    counts = np.array(counts)
    pi = np.exp(log_pi)
    # Mean count N pi (5 standard errors of the mean over 200 draws) and the
    # multinomial spread N pi (1 - pi) (within 30 %), which systematic lacks.
    se = np.sqrt(num * pi * (1 - pi) / draws)
    assert np.all(np.abs(counts.mean(axis=0) - num * pi) < 5 * se)
    np.testing.assert_allclose(counts.var(axis=0), num * pi * (1 - pi), rtol=0.3)


def test_mppi_with_update_std_matches_weighted_moments():
    key = jax.random.key(4)
    temperature = 0.3
    planner = presets.mppi(
        horizon=H,
        action_dim=NU,
        num_samples=N,
        num_iterations=1,
        temperature=temperature,
        update_std=True,
        smoothing=0.2,
        init_std=0.4,
        std_min=0.05,
    )
    state = planner.init(jax.random.key(0))
    r1, r2 = _standard()
    with r1, r2:
        controls, new_state, info = jax.jit(planner.plan)(key, state, Quad())
    key_sample = iteration_keys(key)[0]
    noise = np.asarray(base_normal(key_sample, (N, H, NU)), np.float64)
    samples = np.clip(0.4 * noise, -1.0, 1.0)
    costs = np_cost(samples)
    # Eq. (34): exp(-(c - c_min) / ((c_max - c_min) lambda)), normalised.
    logits = -(costs - costs.min()) / ((costs.max() - costs.min()) * temperature)
    w = np.exp(logits) / np.sum(np.exp(logits))
    mean = np.tensordot(w, samples, axes=1)
    var = np.tensordot(w, (samples - mean) ** 2, axes=1)
    mean = 0.2 * 0.0 + 0.8 * mean
    std = np.maximum(np.sqrt(0.2 * 0.4**2 + 0.8 * var), 0.05)
    np.testing.assert_allclose(np.exp(info.log_weights), w, atol=1e-6)
    np.testing.assert_allclose(new_state.dist.mean, mean, atol=1e-5)
    np.testing.assert_allclose(new_state.dist.std, std, atol=1e-5)
    np.testing.assert_allclose(controls, mean, atol=1e-5)
    # The fixed-covariance MPPI (Williams et al.) keeps its spread at init_std.
    fixed = presets.mppi_fixed_cov(
        horizon=H, action_dim=NU, num_samples=N, num_iterations=1, init_std=0.4
    )
    with r1, r2:
        _, fixed_state, _ = jax.jit(fixed.plan)(
            key, fixed.init(jax.random.key(0)), Quad()
        )
    np.testing.assert_array_equal(
        fixed_state.dist.std, np.full((H, NU), 0.4, np.float32)
    )


def np_gaussian_em_step(samples, costs, temperature):
    """One EM step of a diagonal Gaussian under MPPI's weights (eq. 34), by loops."""
    lo, hi = min(costs), max(costs)
    logits = [-(c - lo) / ((hi - lo) * temperature) for c in costs]
    top = max(logits)
    unnorm = [math.exp(x - top) for x in logits]
    w = [u / sum(unnorm) for u in unnorm]
    mean = sum(wk * a for wk, a in zip(w, samples, strict=True))
    var = sum(wk * (a - mean) ** 2 for wk, a in zip(w, samples, strict=True))
    return np.array(w), mean, np.sqrt(var)


def test_default_mppi_is_one_em_step_of_a_gaussian_then_resets_sigma():
    # The paper's MPPI, VIMPC('MPPI', 'Gaussian', False), with the preset's plain
    # defaults: eq. (4) matches mean and variance under exponential weights with no
    # smoothing, and alg. 2, l. 12 resets Sigma at the next MPC step.
    key, init_std = jax.random.key(11), 0.5
    planner = presets.mppi(horizon=H, action_dim=NU, num_samples=N, num_iterations=1)
    r1, r2 = _standard()
    with r1, r2:
        controls, state, info = jax.jit(planner.plan)(
            key, planner.init(jax.random.key(0)), Quad()
        )
        shifted = planner.shift(state, 1)
    noise = np.asarray(base_normal(iteration_keys(key)[0], (N, H, NU)), np.float64)
    samples = list(np.clip(init_std * noise, -1.0, 1.0))
    costs = [float(np.sum((a - TARGET) ** 2)) for a in samples]
    w, mean, std = np_gaussian_em_step(samples, costs, temperature=0.1)
    np.testing.assert_allclose(np.exp(info.log_weights), w, atol=1e-6)
    np.testing.assert_allclose(state.dist.mean, mean, atol=1e-5)
    np.testing.assert_allclose(state.dist.std, np.maximum(std, 1e-3), atol=1e-5)
    np.testing.assert_allclose(controls, mean, atol=1e-5)
    assert np.mean(np.asarray(state.dist.std)) < 0.9 * init_std  # the variance moved
    # The shift: the mean moves one step and repeats its last entry; Sigma is reset.
    np.testing.assert_allclose(shifted.dist.mean[:-1], mean[1:], atol=1e-5)
    np.testing.assert_allclose(shifted.dist.mean[-1], mean[-1], atol=1e-5)
    np.testing.assert_array_equal(shifted.dist.std, np.full((H, NU), init_std))


@pytest.mark.parametrize("name", ["cem", "mppi", "prop_cem", "cmaes"])
def test_gaussian_presets_reset_sigma_unless_asked_not_to(name):
    r1, r2 = _standard()
    stds = {}
    for reset in (True, False):
        planner = getattr(presets, name)(
            horizon=H,
            action_dim=NU,
            num_samples=N,
            num_iterations=2,
            init_std=0.4,
            reset_std=reset,
        )
        with r1, r2:
            _, state, _ = jax.jit(planner.plan)(
                jax.random.key(2), planner.init(jax.random.key(0)), Quad()
            )
            stds[reset] = np.asarray(planner.shift(state, 1).dist.std)
        matched = np.asarray(state.dist.std)
    np.testing.assert_array_equal(stds[True], np.full((H, NU), 0.4, np.float32))
    # reset_std=False carries the matched spread of the remaining steps and gives
    # the filled step the initial one.
    np.testing.assert_array_equal(stds[False][:-1], matched[1:])
    np.testing.assert_array_equal(stds[False][-1], np.full((NU,), 0.4, np.float32))
    assert np.all(matched < 0.4)


@pytest.mark.parametrize("name", ["cem", "paets"])
def test_include_nominal_evaluates_the_current_mean_as_sample_zero(name):
    key = jax.random.key(6)
    factory = presets.cem if name == "cem" else presets.paets
    planner = factory(
        horizon=H, action_dim=NU, num_samples=N, num_iterations=1, include_nominal=True
    )
    if name == "cem":
        mean = rng.uniform(-0.4, 0.4, (H, NU))
        state = planner.init(jax.random.key(0), jnp.asarray(mean, jnp.float32))
    else:
        log_pi, means, stds = _mixture_params()
        state = _mixture_state(log_pi, means, stds)
        mean = means[int(np.argmax(log_pi))]  # the executed ("heaviest") sequence
    r1, r2 = _standard()
    with r1, r2:
        _, _, info = jax.jit(planner.plan)(key, state, Quad())
        _, _, plain = jax.jit(
            factory(horizon=H, action_dim=NU, num_samples=N, num_iterations=1).plan
        )(key, state, Quad())
    np.testing.assert_allclose(info.costs[0], np_cost(mean[None])[0], rtol=1e-5)
    # Only sample 0 is replaced.
    np.testing.assert_allclose(info.costs[1:], plain.costs[1:], rtol=1e-6)
    assert abs(float(plain.costs[0]) - float(info.costs[0])) > 1e-3


@pytest.mark.parametrize("selection", ["heaviest", "weighted", "sample"])
def test_mixture_selection_executes_the_documented_sequence(selection):
    log_pi, means, stds = _mixture_params()
    key = jax.random.key(8)
    planner = _paets(0.5, selection=selection)
    r1, r2 = _standard()
    with r1, r2:
        controls, state, _ = jax.jit(planner.plan)(
            key, _mixture_state(log_pi, means, stds), Quad()
        )
    pi = np.exp(np.asarray(state.dist.log_pi, np.float64))
    new_means = np.asarray(state.dist.means, np.float64)
    if selection == "heaviest":
        expected = new_means[np.argmax(pi)]
    elif selection == "weighted":
        expected = np.einsum("m,mhu->hu", pi, new_means)
    else:
        # The component drawn by weight with the key left after the last iteration.
        key_last, _ = jax.random.split(key)
        expected = new_means[int(jax.random.categorical(key_last, state.dist.log_pi))]
    np.testing.assert_allclose(controls, np.clip(expected, -1, 1), atol=1e-6)
    if selection == "weighted":
        # A blend of distinct means is none of them.
        assert np.min(np.abs(new_means - expected[None]).max(axis=(1, 2))) > 1e-2


def test_info_is_the_last_iterations_and_step_counts_plans():
    """With two iterations, info is the second's; ``step`` counts plans, not iterations."""
    key = jax.random.key(12)
    two = presets.cem(horizon=H, action_dim=NU, num_samples=N, num_iterations=2)
    one = presets.cem(horizon=H, action_dim=NU, num_samples=N, num_iterations=1)
    r1, r2 = _standard()
    with r1, r2:
        _, state2, info2 = jax.jit(two.plan)(key, two.init(None), Quad())
        # Iteration 2 of a plan uses the key that iteration 1 passes on.
        key_next, _ = jax.random.split(key)
        _, mid, _ = jax.jit(one.plan)(key, one.init(None), Quad())
        _, _, info_last = jax.jit(one.plan)(key_next, mid, Quad())
    np.testing.assert_allclose(info2.costs, info_last.costs, rtol=1e-6)
    np.testing.assert_allclose(info2.log_weights, info_last.log_weights, atol=1e-6)
    assert int(state2.step) == 1 and int(mid.step) == 1


class TwoParticles(eqx.Module):
    """P = 2 trajectory costs per sequence: the quadratic cost and three times it."""

    def evaluate(self, key, controls):
        del key
        target = jnp.asarray(TARGET, controls.dtype)
        cost = jnp.sum((controls - target[None]) ** 2, axis=(1, 2))
        return jnp.stack([cost, 3.0 * cost], axis=1)


@pytest.mark.parametrize("aggregation", ["mean_cost", "mean_likelihood"])
def test_w_and_w_prime_inside_the_planner(aggregation):
    # Okada & Taniguchi sec. 2.2 / app. B: W' = f(E[r]) or W = E[f(r)] over the P
    # trajectory samples of each sequence; MPPI on raw costs, f = exp(-c / lambda).
    key, temperature = jax.random.key(14), 0.5
    planner = presets.mppi(
        horizon=H,
        action_dim=NU,
        num_samples=N,
        num_iterations=1,
        temperature=temperature,
        normalize=False,
        aggregation=aggregation,
    )
    r1, r2 = _standard()
    with r1, r2:
        _, _, info = jax.jit(planner.plan)(key, planner.init(None), TwoParticles())
    noise = np.asarray(base_normal(iteration_keys(key)[0], (N, H, NU)), np.float64)
    cost = np_cost(np.clip(0.5 * noise, -1.0, 1.0))
    costs = np.stack([cost, 3.0 * cost], axis=1)
    if aggregation == "mean_cost":
        log_lik = -costs.mean(axis=1) / temperature
    else:
        log_lik = np.log(np.mean(np.exp(-costs / temperature), axis=1))
    w = np.exp(log_lik - np_lse(log_lik))
    np.testing.assert_allclose(np.exp(info.log_weights), w, atol=1e-5)


def test_include_nominal_clips_an_out_of_box_mean():
    # A user nominal outside [-1, 1] is evaluated as the clipped sequence it would run.
    planner = presets.cem(
        horizon=H, action_dim=NU, num_samples=N, num_iterations=1, include_nominal=True
    )
    nominal = jnp.full((H, NU), -2.0).at[0].set(3.0)
    r1, r2 = _standard()
    with r1, r2:
        _, _, info = jax.jit(planner.plan)(
            jax.random.key(2), planner.init(None, nominal), Quad()
        )
    clipped = np.clip(np.asarray(nominal, np.float64), -1.0, 1.0)
    np.testing.assert_allclose(info.costs[0], np_cost(clipped[None])[0], rtol=1e-5)


class FlatCosts(eqx.Module):
    """A problem that returns costs ``[N]`` (no P axis), or ``[N - 1, 1]``."""

    short: bool = False

    def evaluate(self, key, controls):
        costs = Quad().evaluate(key, controls)
        return costs[1:] if self.short else costs[:, 0]


@pytest.mark.parametrize("short", [False, True])
def test_costs_of_the_wrong_shape_are_refused_with_their_shape(short):
    planner = presets.cem(horizon=H, action_dim=NU, num_samples=N, num_iterations=1)
    shape = (N - 1, 1) if short else (N,)
    with pytest.raises(
        ValueError,
        match=rf"costs of shape \[N={N}, P\], got shape {re.escape(str(shape))}",
    ):
        planner.plan(jax.random.key(0), planner.init(None), FlatCosts(short))


def test_sampling_planner_defaults_bounds_and_noise_generator():
    from vimpc import optimality as opt
    from vimpc.distributions import gaussian
    from vimpc.planners.sampling import sampling_planner

    dist = gaussian(horizon=H, action_dim=NU)

    def build(**kw):
        return sampling_planner(
            distribution=dist, transform=opt.elites(num_elites=5), num_samples=N, **kw
        )

    key = jax.random.key(3)
    default, one = build(), build(num_iterations=1)
    controls, state, info = jax.jit(default.plan)(key, default.init(None), Quad())
    again = jax.jit(one.plan)(key, one.init(None), Quad())
    # One iteration by default, and the plan counter is an int32.
    np.testing.assert_array_equal(np.asarray(controls), np.asarray(again[0]))
    assert state.step.dtype == jnp.int32 and int(state.step) == 1
    # The info of a sampling planner: q's component weights (one for a Gaussian),
    # one ESS "depth" (the weights' ESS: 5 equal elites), the count of finite costs.
    np.testing.assert_array_equal(np.asarray(info.component_weights), [1.0])
    np.testing.assert_allclose(np.asarray(info.ess_per_depth), [5.0], rtol=1e-6)
    assert int(info.num_finite) == N and info.num_finite.dtype == jnp.int32
    # The noise generator is passed on (philox draws other numbers) and checked.
    philox = build(noise_generator="philox")
    _, _, info_philox = jax.jit(philox.plan)(key, philox.init(None), Quad())
    assert not np.allclose(np.asarray(info.costs), np.asarray(info_philox.costs))
    draws = default.posterior(key, state, 5)[0]
    assert not np.allclose(
        np.asarray(draws), np.asarray(philox.posterior(key, state, 5)[0])
    )
    with pytest.raises(ValueError, match="unknown noise generator 'bogus'"):
        build(noise_generator="bogus")
    # select_best_component: as many samples as components is enough.
    mix = mixture(horizon=H, action_dim=NU, num_components=4)
    sampling_planner(
        distribution=mix,
        transform=opt.elites(num_elites=1),
        num_samples=4,
        select_best_component=True,
    )
    with pytest.raises(
        ValueError, match="select_best_component needs num_samples >= 4"
    ):
        sampling_planner(
            distribution=mix,
            transform=opt.elites(num_elites=1),
            num_samples=3,
            select_best_component=True,
        )


def test_include_nominal_with_a_sampled_selection_draws_the_nominal_with_its_key():
    # include_nominal evaluates q's executed sequence; with selection="sample" that
    # needs the key the planner sets aside for it.
    planner = presets.paets(
        horizon=H,
        action_dim=NU,
        num_samples=N,
        num_iterations=1,
        include_nominal=True,
        selection="sample",
    )
    log_pi, means, stds = _mixture_params()
    _, _, info = jax.jit(planner.plan)(
        jax.random.key(6), _mixture_state(log_pi, means, stds), Quad()
    )
    assert np.all(np.isfinite(np.asarray(info.costs)))


def test_posterior_shift_last_iteration_info_and_clipped_plan():
    # posterior: q's own draws with uniform weights, from the planner's key path
    # (split into the base-noise key and the component key); shift keeps the plan
    # counter; info is the last of three iterations; the executed plan is clipped to
    # the box even when smoothing keeps part of an out-of-box nominal.
    from vimpc.noise import normal

    planner = presets.paets(horizon=H, action_dim=NU, num_samples=N, num_iterations=3)
    log_pi, means, stds = _mixture_params()
    state = _mixture_state(log_pi, means, stds)
    key = jax.random.key(21)
    draws, log_w = planner.posterior(key, state, 7)
    key_sample, key_assign = jax.random.split(key)
    dist = mixture(horizon=H, action_dim=NU, num_components=M)
    want = dist.sample(key_assign, state.dist, normal(key_sample, (7, H, NU)))
    np.testing.assert_allclose(np.asarray(draws), np.asarray(want), rtol=1e-6)
    np.testing.assert_allclose(np.asarray(log_w), np.full(7, -np.log(7)), rtol=1e-6)
    # components: q's means, clipped to the box, and its weights; the static sizes.
    wide = _mixture_state(log_pi, 3.0 * means, stds)  # means out of the box too
    comp_means, comp_weights = planner.components(wide)
    assert np.abs(3.0 * means).max() > 1.0
    np.testing.assert_allclose(
        np.asarray(comp_means), np.clip(3.0 * means, -1, 1), rtol=1e-6
    )
    np.testing.assert_allclose(np.asarray(comp_weights), np.exp(log_pi), rtol=1e-6)
    assert (planner.horizon, planner.action_dim) == (H, NU)
    controls, new_state, info = jax.jit(planner.plan)(key, state, Quad())
    assert int(planner.shift(new_state, 1).step) == 1
    # Three iterations: info is the third's, which plans from the second's q.
    one = presets.paets(horizon=H, action_dim=NU, num_samples=N, num_iterations=1)
    two = presets.paets(horizon=H, action_dim=NU, num_samples=N, num_iterations=2)
    _, mid, _ = jax.jit(two.plan)(key, state, Quad())
    key_third = jax.random.split(jax.random.split(key)[0])[0]
    _, _, info_third = jax.jit(one.plan)(
        key_third, mid._replace(step=state.step), Quad()
    )
    np.testing.assert_allclose(info.costs, info_third.costs, rtol=1e-5)
    # Smoothing 0.9 keeps 90 % of a nominal at +-3 (out of the box): the plan is
    # clipped at both bounds.
    smooth = presets.cem(
        horizon=H, action_dim=NU, num_samples=N, num_iterations=1, smoothing=0.9
    )
    nominal = jnp.where(jnp.arange(NU)[None] % 2 == 0, 3.0, -3.0) * jnp.ones((H, 1))
    plan, _, _ = jax.jit(smooth.plan)(key, smooth.init(None, nominal), Quad())
    np.testing.assert_array_equal(np.asarray(plan), np.clip(np.asarray(nominal), -1, 1))
