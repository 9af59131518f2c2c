"""Ensemble training: NLL closed form, linear-system recovery, errors."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc.models import train as tr
from vimpc.models.ensemble import ensemble


def test_gaussian_nll_matches_closed_form():
    rng = np.random.default_rng(0)
    mean = rng.normal(size=(7, 3)).astype(np.float32)
    logvar = rng.normal(size=(7, 3)).astype(np.float32)
    y = rng.normal(size=(7, 3)).astype(np.float32)
    var = np.exp(logvar.astype(np.float64))
    logpdf = -0.5 * np.log(2 * math.pi * var) - 0.5 * (y - mean) ** 2 / var
    ref = -logpdf.sum(axis=1).mean()
    out = tr.gaussian_nll(jnp.asarray(mean), jnp.asarray(logvar), jnp.asarray(y))
    np.testing.assert_allclose(float(out), ref, rtol=1e-5)


def test_member_loss_adds_bound_and_decay():
    model = ensemble(
        key=jax.random.key(0), state_dim=2, action_dim=1, num_members=1, hidden=(4,)
    )
    member = jax.tree.map(lambda a: a[0], model.members)
    x, y = jnp.zeros((3, 3)), jnp.zeros((3, 2))
    cfg = tr.TrainConfig(weight_decay=(0.1, 0.2), bound_weight=0.01)
    mean, logvar = member(x)
    expected = float(tr.gaussian_nll(mean, logvar, y))
    expected += 0.01 * (2 * 0.5 - 2 * (-10.0))
    expected += 0.1 * 0.5 * float(jnp.sum(member.weights[0] ** 2))
    expected += 0.2 * 0.5 * float(jnp.sum(member.weights[1] ** 2))
    np.testing.assert_allclose(
        float(tr.member_loss(member, x, y, cfg)), expected, rtol=1e-5
    )


def linear_data(num, seed=0, noise=0.01):
    A = np.array([[0.9, 0.1], [-0.1, 0.95]], np.float32)
    B = np.array([[0.0], [0.1]], np.float32)
    rng = np.random.default_rng(seed)
    s = rng.normal(size=(num, 2)).astype(np.float32)
    a = rng.uniform(-1, 1, size=(num, 1)).astype(np.float32)
    ns = s @ A.T + a @ B.T + noise * rng.normal(size=(num, 2)).astype(np.float32)
    return A, B, s, a, ns


def test_training_recovers_linear_system():
    A, B, s, a, ns = linear_data(1500)
    key = jax.random.key(0)
    model = ensemble(
        key=key,
        state_dim=2,
        action_dim=1,
        num_members=3,
        hidden=(32, 32),
        propagation="expectation",
    )
    cfg = tr.TrainConfig(max_epochs=60, patience=10, weight_decay=())
    opt = tr.init_optimizer(cfg, model)
    model, opt, info = tr.fit(
        key, model, opt, s, a, ns, config=cfg, compile_fn=eqx.filter_jit
    )
    assert info.num_holdout == 150 and info.num_train == 1350
    _, _, st, at, nst = linear_data(200, seed=1, noise=0.0)
    pred = model.step(key, None, jnp.asarray(st), jnp.asarray(at))
    # Noise std is 0.01; a few epochs of a small MLP get the mean within ~0.03.
    err = np.abs(np.asarray(pred) - nst)
    assert err.mean() < 0.02, err.mean()
    # The learned noise level approaches the true one (log var = log 1e-4 = -9.2).
    _, logvar = model.predict_all(jnp.asarray(st), jnp.asarray(at))
    assert float(jnp.mean(logvar)) < -6.0
    # Hold-out MSE close to the irreducible noise variance 1e-4.
    assert np.all(info.holdout_mse < 1e-3)


def test_fit_is_deterministic_and_keeps_best():
    _, _, s, a, ns = linear_data(300)
    key = jax.random.key(3)
    model = ensemble(key=key, state_dim=2, action_dim=1, num_members=2, hidden=(8,))
    cfg = tr.TrainConfig(max_epochs=3)
    outs = []
    for _ in range(2):
        opt = tr.init_optimizer(cfg, model)
        m, _, info = tr.fit(
            key, model, opt, s, a, ns, config=cfg, compile_fn=eqx.filter_jit
        )
        outs.append((m, info))
    for x, y in zip(
        jax.tree.leaves(outs[0][0]), jax.tree.leaves(outs[1][0]), strict=True
    ):
        np.testing.assert_array_equal(x, y)
    # The kept parameters are those of the best hold-out epoch, so their hold-out MSE
    # is the reported one (recomputed here from the same split).
    m, info = outs[0]
    inputs, targets = tr.transitions(m, s, a, ns)
    holdout = tr._rng(key).permutation(len(s))[: info.num_holdout]
    x = m.normalizer.normalize(jnp.asarray(inputs[holdout]))
    mean, _ = m.predict_members(jnp.broadcast_to(x[None], (2,) + x.shape))
    mse = np.mean((np.asarray(mean) - targets[holdout][None]) ** 2, axis=(1, 2))
    np.testing.assert_allclose(mse, info.holdout_mse, rtol=1e-4)


def test_empty_data_and_bad_shapes_raise():
    key = jax.random.key(0)
    model = ensemble(key=key, state_dim=2, action_dim=1, num_members=2, hidden=(8,))
    opt = tr.init_optimizer(tr.TrainConfig(), model)
    with pytest.raises(ValueError, match="replay buffer is empty"):
        tr.fit(key, model, opt, np.zeros((0, 2)), np.zeros((0, 1)), np.zeros((0, 2)))
    with pytest.raises(ValueError, match=r"states must have shape \[B, 2\]"):
        tr.fit(key, model, opt, np.zeros((5, 3)), np.zeros((5, 1)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="batch_size"):
        tr.TrainConfig(batch_size=0)


def test_normalized_targets_fit_large_scale_changes():
    # The linear system with one state dimension in units 100x larger: from the PETS
    # initialisation a short fit on the raw changes barely moves (the Gaussian NLL is
    # swamped by the large residuals), one on standardised changes fits both.
    _, _, s, a, ns = linear_data(600)
    scale = np.array([1.0, 100.0], np.float32)
    s, ns = s * scale, ns * scale
    _, _, st, at, nst = linear_data(200, seed=1, noise=0.0)
    st, nst = st * scale, nst * scale
    key = jax.random.key(0)
    errs = {}
    for flag in (False, True):
        model = ensemble(
            key=key, state_dim=2, action_dim=1, num_members=2, hidden=(32, 32)
        )
        cfg = tr.TrainConfig(max_epochs=30, patience=30, normalize_targets=flag)
        opt = tr.init_optimizer(cfg, model)
        model, _, info = tr.fit(
            key, model, opt, s, a, ns, config=cfg, compile_fn=eqx.filter_jit
        )
        pred = model.with_propagation("expectation").step(
            key, None, jnp.asarray(st), jnp.asarray(at)
        )
        # Error relative to the spread of the true change, per dimension.
        rel = np.mean((np.asarray(pred) - nst) ** 2, 0) / np.var(nst - st, 0)
        errs[flag] = rel
        if flag:
            out = model.output_normalizer
            delta = ns - s
            np.testing.assert_allclose(out.std, delta.std(0), rtol=0.2)
    assert np.all(errs[True] < 0.05), errs
    assert np.all(errs[True] < errs[False]), errs


def test_output_normalizer_maps_members_to_state_units():
    from vimpc.models.normalizer import Normalizer

    model = ensemble(
        key=jax.random.key(1), state_dim=2, action_dim=1, num_members=2, hidden=(8,)
    )
    mu, sigma = jnp.asarray([1.0, -2.0]), jnp.asarray([0.5, 10.0])
    scaled = eqx.tree_at(lambda m: m.output_normalizer, model, Normalizer(mu, sigma))
    x = jnp.asarray(np.random.default_rng(0).normal(size=(2, 5, 3)), jnp.float32)
    mean0, logvar0 = model.predict_members(x)
    mean1, logvar1 = scaled.predict_members(x)
    m0, lv0 = np.asarray(mean0), np.asarray(logvar0)
    np.testing.assert_allclose(
        mean1, m0 * np.asarray(sigma) + np.asarray(mu), rtol=1e-5, atol=1e-5
    )
    np.testing.assert_allclose(logvar1, lv0 + 2 * np.log(np.asarray(sigma)), rtol=1e-5)
    # The NLL in state units is the standardised NLL plus sum(log sigma).
    y = jnp.asarray(np.random.default_rng(1).normal(size=(5, 2)), jnp.float32)
    nll_state = tr.gaussian_nll(mean1[0], logvar1[0], y * sigma[None] + mu[None])
    nll_std = tr.gaussian_nll(mean0[0], logvar0[0], y)
    np.testing.assert_allclose(
        float(nll_state), float(nll_std + jnp.log(sigma).sum()), rtol=1e-5
    )


def test_fixed_split_only_grows_with_the_data():
    small_hold, small_train = tr.fixed_split(300, 0.1, 5000)
    hold, train = tr.fixed_split(1000, 0.1, 5000)
    # A partition; about the requested share of every run of transitions.
    assert np.array_equal(np.sort(np.concatenate([hold, train])), np.arange(1000))
    for lo in range(0, 1000, 100):
        share = np.mean((hold >= lo) & (hold < lo + 100)) * hold.size / 100
        assert 0.05 <= share <= 0.15, share
    # What was held out stays held out, what was trained on stays training data.
    assert set(small_hold) <= set(hold) and set(small_train) <= set(train)
    capped, rest = tr.fixed_split(1000, 0.1, 20)
    assert capped.size == 20 and np.array_equal(capped, hold[:20])
    assert tr.fixed_split(1, 0.9, 10)[0].size == 0


def test_fixed_holdout_fit_uses_the_fixed_split():
    _, _, s, a, ns = linear_data(300)
    key = jax.random.key(3)
    model = ensemble(key=key, state_dim=2, action_dim=1, num_members=2, hidden=(8,))
    cfg = tr.TrainConfig(max_epochs=3, fixed_holdout=True)
    m, _, info = tr.fit(
        key,
        model,
        tr.init_optimizer(cfg, model),
        s,
        a,
        ns,
        config=cfg,
        compile_fn=eqx.filter_jit,
    )
    hold, _ = tr.fixed_split(300, cfg.holdout_fraction, cfg.max_holdout)
    assert info.num_holdout == hold.size and info.num_train == 300 - hold.size
    inputs, targets = tr.transitions(m, s, a, ns)
    x = m.normalizer.normalize(jnp.asarray(inputs[hold]))
    mean, _ = m.predict_members(jnp.broadcast_to(x[None], (2,) + x.shape))
    mse = np.mean((np.asarray(mean) - targets[hold][None]) ** 2, axis=(1, 2))
    np.testing.assert_allclose(mse, info.holdout_mse, rtol=1e-4)
