"""SAC (rl/sac.py): the soft Bellman targets, the squashed Gaussian density, a bandit.

Every reference is computed independently in NumPy (float64) from the networks'
weights: the MLPs are re-evaluated layer by layer, the densities by the change of
variables written out, never by calling the code under test.
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc.planners.proposals import (
    TanhGaussianProposal,
    tanh_gaussian_log_prob,
    tanh_gaussian_sample,
)
from vimpc.rl import sac

SMALL = sac.SACConfig(hidden_width=16, hidden_layers=2, batch_size=32)


def _np_mlp(mlp: eqx.nn.MLP, x: np.ndarray) -> np.ndarray:
    """An equinox ReLU MLP evaluated in NumPy float64, ``x[B, in] -> [B, out]``."""
    h = np.asarray(x, np.float64)
    for i, layer in enumerate(mlp.layers):
        w = np.asarray(layer.weight, np.float64)
        b = np.asarray(layer.bias, np.float64)
        h = h @ w.T + b
        if i < len(mlp.layers) - 1:
            h = np.maximum(h, 0.0)
    return h


def _np_tanh_gaussian_log_prob(actions, mean, std):
    """log p(a) of a = tanh(u), u ~ N(mean, std^2): p_u(atanh a) / |da/du|."""
    u = np.arctanh(actions)
    log_normal = -0.5 * ((u - mean) / std) ** 2 - np.log(std) - 0.5 * np.log(2 * np.pi)
    return np.sum(log_normal - np.log(1.0 - actions**2), axis=-1)


def _batch(key, num, state_dim, action_dim, terminal_every=3):
    ks, ka, kr, kn = jax.random.split(key, 4)
    return sac.Batch(
        states=jax.random.normal(ks, (num, state_dim)),
        actions=jax.random.uniform(ka, (num, action_dim), minval=-1.0, maxval=1.0),
        rewards=jax.random.normal(kr, (num,)),
        next_states=jax.random.normal(kn, (num, state_dim)),
        terminals=(jnp.arange(num) % terminal_every == 0).astype(jnp.float32),
    )


def test_tanh_gaussian_log_prob_is_the_change_of_variables(key):
    # float32 against float64; |u| <= 2.5 keeps atanh(tanh(u)) accurate in NumPy.
    k1, k2, k3 = jax.random.split(key, 3)
    mean = jax.random.normal(k1, (64, 3))
    log_std = jax.random.uniform(k2, (64, 3), minval=-1.5, maxval=0.5)
    u = jnp.clip(mean + jnp.exp(log_std) * jax.random.normal(k3, (64, 3)), -2.5, 2.5)
    got = np.asarray(tanh_gaussian_log_prob(u, mean, log_std))
    want = _np_tanh_gaussian_log_prob(
        np.tanh(np.asarray(u, np.float64)),
        np.asarray(mean, np.float64),
        np.exp(np.asarray(log_std, np.float64)),
    )
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4)


def test_tanh_gaussian_density_integrates_to_one():
    # A 1-D density on (-1, 1): the trapezoid rule on 200k points is exact to 1e-4
    # here (the density vanishes at both ends for these parameters).
    grid = np.linspace(-1 + 1e-7, 1 - 1e-7, 200_001)
    u = jnp.asarray(np.arctanh(grid)[:, None], jnp.float32)
    for mean, log_std in [(0.3, -0.5), (-1.0, 0.0), (1.5, -1.0)]:
        log_p = tanh_gaussian_log_prob(
            u, jnp.full_like(u, mean), jnp.full_like(u, log_std)
        )
        mass = np.trapezoid(np.exp(np.asarray(log_p, np.float64)), grid)
        assert abs(mass - 1.0) < 1e-3, (mean, log_std, mass)


def test_tanh_gaussian_log_prob_stays_finite_where_tanh_rounds_to_one():
    # At |u| = 12, tanh(u) == 1 in float32 and log(1 - a^2) would be -inf; the
    # stable form gives log(1 - tanh^2 u) ~ 2 log 2 - 2 |u| (error < 1e-9 here).
    u = jnp.asarray([[12.0], [-12.0]])
    zeros = jnp.zeros_like(u)
    got = np.asarray(tanh_gaussian_log_prob(u, zeros, zeros))
    want = -0.5 * 144.0 - 0.5 * math.log(2 * math.pi) - (2 * math.log(2) - 24.0)
    np.testing.assert_allclose(got, [want, want], rtol=1e-6)


def test_tanh_gaussian_proposal_log_prob_matches_its_samples(key):
    k_net, k_draw = jax.random.split(key)
    policy = sac.init(k_net, state_dim=3, action_dim=2, config=SMALL).networks.policy
    proposal = TanhGaussianProposal(policy)
    states = jax.random.normal(key, (50, 3))
    nominal = jnp.zeros((2,))
    actions, log_prob = eqx.filter_jit(proposal.sample)(k_draw, states, nominal)
    assert actions.shape == (50, 2) and log_prob.shape == (50,)
    assert bool(jnp.all(jnp.abs(actions) < 1.0))
    # Re-evaluated from the actions through atanh (float32: 1e-3).
    np.testing.assert_allclose(
        np.asarray(eqx.filter_jit(proposal.log_prob)(states, actions, nominal)),
        np.asarray(log_prob),
        rtol=1e-3,
        atol=1e-3,
    )


def test_q_target_is_the_soft_bellman_backup(key):
    state = sac.init(key, state_dim=3, action_dim=2, config=SMALL)
    batch = _batch(jax.random.fold_in(key, 1), 7, 3, 2)
    got = np.asarray(
        sac.q_target(state.target_value, batch, reward_scale=5.0, discount=0.9)
    )
    next_v = _np_mlp(state.target_value.mlp, np.asarray(batch.next_states))[:, 0]
    terminals = np.asarray(batch.terminals, np.float64)
    want = 5.0 * np.asarray(batch.rewards) + 0.9 * (1.0 - terminals) * next_v
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
    # A terminal transition does not bootstrap: its target is the scaled reward.
    first = int(np.argmax(terminals))
    assert got[first] == pytest.approx(5.0 * float(batch.rewards[first]), abs=1e-6)


def test_value_target_is_min_q_minus_weighted_log_prob(key):
    config = sac.SACConfig(hidden_width=16, entropy_weight=0.3)
    nets = sac.init(key, state_dim=3, action_dim=2, config=config).networks
    states = jax.random.normal(jax.random.fold_in(key, 2), (9, 3))
    k_act = jax.random.fold_in(key, 3)
    got, got_log_prob = sac.value_target(k_act, nets, states)

    # The same standard-normal noise, then everything in NumPy.
    eps = np.asarray(jax.random.normal(k_act, (9, 2)), np.float64)
    out = _np_mlp(nets.policy.mlp, np.asarray(states))
    mean = out[:, :2]
    log_std = np.clip(out[:, 2:], config.log_std_min, config.log_std_max)
    actions = np.tanh(mean + np.exp(log_std) * eps)
    log_prob = _np_tanh_gaussian_log_prob(actions, mean, np.exp(log_std))
    x = np.concatenate([np.asarray(states, np.float64), actions], axis=1)
    q = []
    for i in range(2):
        member = jax.tree.map(
            lambda leaf, i=i: leaf[i] if eqx.is_array(leaf) else leaf, nets.q
        )
        q.append(_np_mlp(member.mlp, x)[:, 0])
    want = np.minimum(q[0], q[1]) - 0.3 * log_prob
    np.testing.assert_allclose(np.asarray(got_log_prob), log_prob, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-4, atol=1e-4)


def test_each_loss_trains_only_its_own_network(key):
    # The Q gradient is that of the Q regression alone (the policy loss goes
    # through frozen Q functions), the V gradient that of the V regression alone.
    config = SMALL
    state = sac.init(key, state_dim=3, action_dim=2, config=config)
    batch = _batch(jax.random.fold_in(key, 4), 16, 3, 2)
    k_loss = jax.random.fold_in(key, 5)
    grads, _ = eqx.filter_jit(eqx.filter_grad(sac.losses, has_aux=True))(
        state.networks, state.target_value, k_loss, batch, config
    )
    y_q = sac.q_target(
        state.target_value, batch, reward_scale=config.reward_scale, discount=0.99
    )

    def q_only(q):
        nets = eqx.tree_at(lambda n: n.q, state.networks, q)
        pred = nets.q_values(batch.states, batch.actions)
        return 0.5 * jnp.mean(jnp.sum((pred - y_q[None]) ** 2, axis=0))

    y_v, _ = eqx.filter_jit(sac.value_target)(k_loss, state.networks, batch.states)

    def v_only(value):
        return 0.5 * jnp.mean((jax.vmap(value)(batch.states) - y_v) ** 2)

    for got, want in [
        (grads.q, eqx.filter_jit(eqx.filter_grad(q_only))(state.networks.q)),
        (grads.value, eqx.filter_jit(eqx.filter_grad(v_only))(state.networks.value)),
    ]:
        for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-5)
    # Fixed entropy weight: no gradient reaches it.
    assert float(grads.log_entropy_weight) == 0.0


def test_one_update_polyak_averages_the_target_and_moves_the_entropy_weight(key):
    config = sac.SACConfig(
        hidden_width=8,
        batch_size=8,
        target_smoothing=0.9,
        learn_entropy_weight=True,
        entropy_weight=1.0,
    )
    state = sac.init(key, state_dim=1, action_dim=1, config=config)
    batch = _batch(jax.random.fold_in(key, 6), 8, 1, 1)
    new, metrics = eqx.filter_jit(sac.update)(
        jax.random.fold_in(key, 7), state, batch, config
    )
    # V_psibar <- 0.9 V_psibar + 0.1 V_psi (the new V_psi), leaf by leaf.
    old_t = jax.tree.leaves(eqx.filter(state.target_value, eqx.is_array))
    new_v = jax.tree.leaves(eqx.filter(new.networks.value, eqx.is_array))
    new_t = jax.tree.leaves(eqx.filter(new.target_value, eqx.is_array))
    for o, v, t in zip(old_t, new_v, new_t, strict=True):
        np.testing.assert_allclose(
            np.asarray(t), 0.9 * np.asarray(o) + 0.1 * np.asarray(v), atol=1e-7
        )
    assert int(new.step) == 1
    # The policy is far more random than the target entropy -nu = -1 nats, so
    # d J / d log b = -E[log pi + target] < 0 ... and Adam's first step lowers the
    # weight by about the learning rate.
    assert float(metrics["entropy"]) > -1.0
    assert float(new.networks.entropy_weight()) < 1.0


def test_sac_solves_a_one_step_bandit(key):
    # One step, always terminal: Q(a) = c r(a) with r(a) = -4 (a - 0.5)^2, so the
    # soft-optimal policy exp(Q / b) peaks at a* = 0.5 with a standard deviation of
    # sqrt(b / 8c) ~ 0.08 (c = 1, b = 0.05). Data: uniform random actions. 500 steps
    # of Adam at 3e-3 (3 x the paper's rate, for a short test) on 32-unit networks;
    # tolerance 0.1 on the greedy action (measured error 0.010 for this key).
    config = sac.SACConfig(
        hidden_width=32,
        batch_size=64,
        reward_scale=1.0,
        entropy_weight=0.05,
        target_smoothing=0.0,
        learning_rate=3e-3,
    )
    num = 512
    k_a, k_init, k_train = jax.random.split(key, 3)
    actions = jax.random.uniform(k_a, (num, 1), minval=-1.0, maxval=1.0)
    data = sac.Batch(
        states=jnp.zeros((num, 1)),
        actions=actions,
        rewards=-4.0 * (actions[:, 0] - 0.5) ** 2,
        next_states=jnp.zeros((num, 1)),
        terminals=jnp.ones((num,)),
    )
    state = sac.init(k_init, state_dim=1, action_dim=1, config=config)
    train = eqx.filter_jit(
        lambda k, s: sac.update_many(
            k, s, data, jnp.asarray(num, jnp.int32), config=config, num_updates=500
        )
    )
    state, metrics = train(k_train, state)
    greedy = sac.policy_action(
        key, state.networks.policy, jnp.zeros((1,)), deterministic=True
    )
    assert abs(float(greedy[0]) - 0.5) < 0.1
    # The soft value of the state, V* = b log int exp(Q(a) / b) da over (-1, 1) (the
    # normaliser of the soft-optimal policy, -0.081), within 0.05 (measured 0.0095;
    # the squashed Gaussian is not exactly exp(Q / b), and V is fitted to
    # one-sample targets).
    grid = np.linspace(-1, 1, 20_001)
    b = config.entropy_weight
    v_star = b * np.log(np.trapezoid(np.exp(-4.0 * (grid - 0.5) ** 2 / b), grid))
    v = float(state.networks.value(jnp.zeros((1,))))
    assert abs(v - v_star) < 0.05, (v, v_star)
    assert np.isfinite(float(metrics["q_loss"]))


def test_transition_buffer_marks_only_terminated_last_steps():
    buffer = sac.TransitionBuffer.empty(2, 1)
    states = np.arange(8, dtype=np.float32).reshape(4, 2)
    actions = np.zeros((3, 1), np.float32)
    buffer = buffer.add_episode(states, actions, np.ones(3), terminated=False)
    buffer = buffer.add_episode(states, actions, np.ones(3), terminated=True)
    np.testing.assert_array_equal(buffer.terminals, [0, 0, 0, 0, 0, 1])
    np.testing.assert_array_equal(buffer.transitions.next_states[2], states[3])
    data, size = buffer.device_batch(capacity=4)
    # The last 4 transitions, in order; padding absent because capacity < size.
    assert int(size) == 4
    np.testing.assert_array_equal(np.asarray(data.terminals), [0, 0, 0, 1])
    data, size = buffer.device_batch(capacity=10)
    assert int(size) == 6 and data.states.shape == (10, 2)
    np.testing.assert_array_equal(np.asarray(data.states[6:]), 0.0)


def test_sample_batch_draws_only_filled_rows(key):
    data = sac.Batch(
        states=jnp.arange(10.0)[:, None],
        actions=jnp.zeros((10, 1)),
        rewards=jnp.zeros((10,)),
        next_states=jnp.zeros((10, 1)),
        terminals=jnp.zeros((10,)),
    )
    batch = sac.sample_batch(key, data, jnp.asarray(3, jnp.int32), 200)
    assert set(np.asarray(batch.states[:, 0]).tolist()) == {0.0, 1.0, 2.0}


def test_tanh_gaussian_sample_is_reparameterised(key):
    mean = jnp.asarray([0.2, -0.4])
    log_std = jnp.asarray([-1.0, 0.0])
    actions, _, pre = tanh_gaussian_sample(key, mean, log_std)
    eps = jax.random.normal(key, (2,))
    np.testing.assert_allclose(
        np.asarray(pre), np.asarray(mean + jnp.exp(log_std) * eps)
    )
    np.testing.assert_allclose(np.asarray(actions), np.tanh(np.asarray(pre)), rtol=1e-6)
