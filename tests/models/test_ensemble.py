"""Probabilistic ensemble: bounds, propagation (TS1, TS-inf, expectation), bad input."""

import inspect
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc import noise as base_noise
from vimpc.models.ensemble import Member, MemberAssignment, bound_logvar
from vimpc.models.ensemble import ensemble as _ensemble
from vimpc.models.normalizer import Normalizer
from vimpc.particles import take_rows
from vimpc.rollout import ModelProblem

# Jitted once per configuration: op-by-op eager dispatch is far slower on 2 cores.
ensemble = eqx.filter_jit(_ensemble)


@eqx.filter_jit
def jstep(model, key, rollout_state, states, actions):
    return model.step(key, rollout_state, states, actions)


@pytest.fixture
def key():
    return jax.random.key(0)


def test_bounded_logvar_within_bounds(key):
    raw = 100.0 * jax.random.normal(key, (1000, 3))
    hi = jnp.asarray([0.5, 1.0, -1.0], jnp.float32)
    lo = jnp.asarray([-10.0, -3.0, -2.0], jnp.float32)
    out = bound_logvar(raw, hi, lo)
    # PETS's bound is soft: the outer softplus can overshoot the upper limit by at
    # most log(1 + exp(-(hi - lo))) (tiny for the default gap of 10.5); the lower
    # limit is strict. 1e-5 covers float32 rounding.
    overshoot = jnp.log1p(jnp.exp(-(hi - lo)))
    assert bool(jnp.all(out <= (hi + overshoot)[None] + 1e-5))
    assert bool(jnp.all(out >= lo[None] - 1e-5))
    assert bool(jnp.any(out > (hi - 0.01)[None]))  # the limits are reached
    default = bound_logvar(raw, jnp.full((3,), 0.5), jnp.full((3,), -10.0))
    assert bool(jnp.all((default <= 0.5 + 1e-4) & (default >= -10.0 - 1e-5)))
    # Inside the band, far from both limits, the map is close to the identity.
    # (deviation <= softplus(-d) ~ exp(-d) at distance d = 2 from a limit).
    mid = jnp.asarray([[-4.0, -1.0, -1.5]], jnp.float32)
    np.testing.assert_allclose(bound_logvar(mid, hi, lo)[:, :2], mid[:, :2], atol=0.02)


def test_member_shapes_float32(key):
    model = ensemble(key=key, state_dim=3, action_dim=2, num_members=4, hidden=(16, 16))
    assert model.members.weights[0].shape == (4, 5, 16)
    assert model.members.weights[-1].shape == (4, 16, 6)
    mean, logvar = model.predict_all(jnp.zeros((7, 3)), jnp.zeros((7, 2)))
    assert mean.shape == logvar.shape == (4, 7, 3)
    assert mean.dtype == jnp.float32


class MockMember(eqx.Module):
    """Predicts delta = member id + 1 in every dim, log-variance -inf (no noise)."""

    member_id: jax.Array
    weights: tuple = ()

    def __call__(self, x):
        mean = jnp.broadcast_to(self.member_id + 1.0, (x.shape[0], 2))
        return mean.astype(jnp.float32), jnp.full((x.shape[0], 2), -60.0, jnp.float32)


def mock_ensemble(key, propagation, num_members=4):
    model = ensemble(
        key=key,
        state_dim=2,
        action_dim=1,
        num_members=num_members,
        hidden=(4,),
        propagation=propagation,
    )
    ids = jnp.arange(num_members, dtype=jnp.float32)
    return eqx.tree_at(
        lambda m: m.members, model, MockMember(ids), is_leaf=lambda x: x is None
    )


def member_trace(model, key, rows, steps):
    """Member id that served each row at each step: ``[steps, rows]``."""
    rollout_state = model.init_rollout(jax.random.fold_in(key, 99), rows)
    ids = []
    states = jnp.zeros((rows, 2), jnp.float32)
    for t in range(steps):
        nxt = jstep(
            model,
            jax.random.fold_in(key, t),
            rollout_state,
            states,
            jnp.zeros((rows, 1), jnp.float32),
        )
        ids.append(np.asarray(nxt - states)[:, 0] - 1.0)
    return np.round(np.stack(ids)).astype(int)


@pytest.mark.parametrize("rows", [20, 22])
def test_ts1_redraws_member_each_step_in_equal_blocks(key, rows):
    ids = member_trace(mock_ensemble(key, "ts1"), key, rows, 6)
    assert ids.min() >= 0 and ids.max() <= 3
    if rows % 4 == 0:
        # A permutation into E blocks: every member serves exactly R / E rows.
        for t in range(6):
            np.testing.assert_array_equal(np.bincount(ids[t], minlength=4), rows // 4)
    # The assignment changes over time (fixed keys, so this is deterministic).
    assert any((ids[t] != ids[0]).any() for t in range(1, 6))


def test_tsinf_keeps_member_per_row(key):
    ids = member_trace(mock_ensemble(key, "tsinf"), key, 20, 6)
    for t in range(6):
        np.testing.assert_array_equal(ids[t], ids[0])
    np.testing.assert_array_equal(np.bincount(ids[0], minlength=4), 5)


def test_tsinf_init_step_is_the_rollout_assignment_per_row(key):
    # init_step draws, per row, the members of init_rollout's permutation under the
    # same key (position i of the blocked layout serves member i // block); the rows
    # then follow any resampling of them.
    model = mock_ensemble(key, "tsinf")
    rows = 22  # not a multiple of E = 4: a padded permutation of 24 positions
    perm = np.asarray(model.init_rollout(key, rows))
    ids = np.empty(rows, int)
    real = perm < rows
    ids[perm[real]] = np.arange(perm.size)[real] // (perm.size // 4)
    assignment = model.init_step(key, rows)
    assert isinstance(assignment, MemberAssignment)
    assert assignment.members.dtype == jnp.int32
    np.testing.assert_array_equal(assignment.members, ids)
    ancestors = jnp.asarray([3, 3, 0, 21, 21, 21] + [5] * 16)
    states = jnp.zeros((rows, 2), jnp.float32)
    actions = jnp.zeros((rows, 1), jnp.float32)
    nxt = jstep(model, key, take_rows(assignment, ancestors), states, actions)
    np.testing.assert_array_equal(np.asarray(nxt)[:, 0] - 1.0, ids[ancestors])
    with pytest.raises(ValueError, match="one member per row"):
        jstep(model, key, take_rows(assignment, ancestors[:5]), states, actions)
    assert model.with_propagation("ts1").init_step(key, rows) is None


def test_expectation_averages_members(key):
    ids = member_trace(mock_ensemble(key, "expectation"), key, 8, 2)
    # Mean of (id + 1) over ids 0..3 is 2.5, i.e. "id" 1.5 for every row.
    model = mock_ensemble(key, "expectation")
    out = jstep(model, key, None, jnp.zeros((8, 2)), jnp.zeros((8, 1)))
    np.testing.assert_allclose(out, 2.5, rtol=1e-6)
    assert ids.shape == (2, 8)


def test_identical_members_expectation_equal_single_member(key):
    single = ensemble(
        key=key,
        state_dim=3,
        action_dim=2,
        num_members=1,
        hidden=(32, 32),
        propagation="expectation",
    )
    stacked = jax.tree.map(lambda a: jnp.concatenate([a] * 5, axis=0), single.members)
    many = eqx.tree_at(
        lambda m: m.members,
        ensemble(
            key=key,
            state_dim=3,
            action_dim=2,
            num_members=5,
            hidden=(32, 32),
            propagation="expectation",
        ),
        stacked,
    )
    states = jax.random.normal(jax.random.fold_in(key, 1), (11, 3))
    actions = jax.random.uniform(jax.random.fold_in(key, 2), (11, 2), minval=-1.0)
    # Identical members: the average is the single member up to summation rounding.
    np.testing.assert_allclose(
        jstep(many, key, None, states, actions),
        jstep(single, key, None, states, actions),
        rtol=1e-6,
        atol=1e-6,
    )
    # And TS1 without noise equals it too (every member is the same network).
    ts1 = many.with_propagation("ts1", deterministic=True)
    np.testing.assert_allclose(
        jstep(ts1, key, None, states, actions),
        jstep(single, key, None, states, actions),
        rtol=1e-6,
        atol=1e-6,
    )


def test_step_matches_numpy_reference(key):
    model = ensemble(
        key=key,
        state_dim=2,
        action_dim=1,
        num_members=2,
        hidden=(8,),
        propagation="expectation",
    )
    states = np.array([[0.1, -0.2], [0.3, 0.4]], np.float32)
    actions = np.array([[0.5], [-1.0]], np.float32)
    w = [np.asarray(x) for x in model.members.weights]
    b = [np.asarray(x) for x in model.members.biases]
    x = np.concatenate([states, actions], axis=1)
    means = []
    for e in range(2):
        h = x @ w[0][e] + b[0][e]
        h = h / (1.0 + np.exp(-h))
        out = h @ w[1][e] + b[1][e]
        means.append(out[:, :2])
    ref = states + np.mean(means, axis=0)
    np.testing.assert_allclose(
        jstep(model, key, None, jnp.asarray(states), jnp.asarray(actions)),
        ref,
        rtol=1e-5,
        atol=1e-6,
    )


def _bf16(a):
    """Round float32 values to bfloat16 (round to nearest even), back in float64."""
    bits = np.asarray(a, np.float32).view(np.uint32).astype(np.uint64)
    rounded = (bits + 0x7FFF + ((bits >> 16) & 1)) >> 16 << 16
    return rounded.astype(np.uint32).view(np.float32).astype(np.float64)


def test_bfloat16_matmuls_match_a_numpy_reference_and_change_only_the_matmuls(key):
    model = ensemble(
        key=key,
        state_dim=3,
        action_dim=2,
        num_members=2,
        hidden=(64, 64),
        propagation="expectation",
    )
    half = model.with_matmul_dtype("bfloat16")
    assert half.matmul_dtype == "bfloat16" and model.matmul_dtype == "float32"
    assert half.propagation == "expectation" and half.num_members == 2
    states = np.asarray(jax.random.normal(jax.random.fold_in(key, 1), (7, 3)))
    actions = np.asarray(jax.random.uniform(jax.random.fold_in(key, 2), (7, 2)))
    w = [np.asarray(x) for x in model.members.weights]
    b = [np.asarray(x) for x in model.members.biases]
    x = np.concatenate([states, actions], axis=1).astype(np.float32)
    means = []
    for e in range(2):
        # Each layer's operands rounded to bfloat16, products summed in float64
        # (the library accumulates in float32), bias and SiLU in float32.
        h = x
        for i in range(3):
            h = (_bf16(h) @ _bf16(w[i][e])).astype(np.float32) + b[i][e]
            if i < 2:
                h = h / (1.0 + np.exp(-h))
        means.append(h[:, :3])
    ref = states + np.mean(means, axis=0)
    got = np.asarray(jstep(half, key, None, jnp.asarray(states), jnp.asarray(actions)))
    full = np.asarray(
        jstep(model, key, None, jnp.asarray(states), jnp.asarray(actions))
    )
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-5)
    # The float32 path is a different, closer computation: the rounding is there.
    assert np.max(np.abs(got - full)) > 1e-6
    assert np.max(np.abs(full - ref)) > np.max(np.abs(got - ref))
    with pytest.raises(ValueError, match="matmul_dtype must be one of .*'float16'"):
        model.with_matmul_dtype("float16")


def test_deterministic_given_key_and_noise_differs_across_keys(key):
    model = ensemble(key=key, state_dim=3, action_dim=1, num_members=5, hidden=(16,))
    s, a = jnp.ones((10, 3)), jnp.zeros((10, 1))
    out1 = jstep(model, key, None, s, a)
    np.testing.assert_array_equal(out1, jstep(model, key, None, s, a))
    assert not np.allclose(out1, jstep(model, jax.random.fold_in(key, 1), None, s, a))


def test_model_problem_costs_shape_with_particles(key):
    model = ensemble(key=key, state_dim=2, action_dim=1, num_members=5, hidden=(8,))
    problem = ModelProblem(
        model=model,
        state=jnp.zeros(2),
        action_dim=1,
        rollouts_per_sample=4,
        cost_fn=lambda s, a, n: jnp.sum(n**2),
    )
    costs = eqx.filter_jit(ModelProblem.evaluate)(problem, key, jnp.zeros((6, 3, 1)))
    assert costs.shape == (6, 4)
    assert bool(jnp.all(jnp.isfinite(costs)))


def test_wrong_state_dimension_raises(key):
    model = ensemble(key=key, state_dim=4, action_dim=1, num_members=2, hidden=(8,))
    with pytest.raises(ValueError, match=r"states must have shape \[R, 4\].*\(3, 5\)"):
        jstep(model, key, None, jnp.zeros((3, 5)), jnp.zeros((3, 1)))
    with pytest.raises(ValueError, match="actions must have shape"):
        jstep(model, key, None, jnp.zeros((3, 4)), jnp.zeros((3, 2)))
    with pytest.raises(ValueError, match="propagation"):
        ensemble(key=key, state_dim=4, action_dim=1, propagation="ts2")
    with pytest.raises(ValueError, match="num_members"):
        ensemble(key=key, state_dim=4, action_dim=1, num_members=0)


def test_member_is_module():
    member = Member(3, 2, (4,), key=jax.random.key(1))
    mean, logvar = member(jnp.zeros((5, 3)))
    assert mean.shape == logvar.shape == (5, 2)


def _angle_features(state):
    # (sin x0, cos x0, x1): a feature map of a different width than the state.
    return jnp.stack([jnp.sin(state[0]), jnp.cos(state[0]), state[1]])


def test_feature_fn_maps_every_state_of_any_batch_shape(key):
    model = _ensemble(
        key=key,
        state_dim=2,
        action_dim=1,
        num_members=2,
        hidden=(8,),
        feature_fn=_angle_features,
    )
    states = jax.random.normal(jax.random.key(1), (3, 4, 2))
    out = np.asarray(model.features(states))
    s = np.asarray(states, np.float64)
    expected = np.stack([np.sin(s[..., 0]), np.cos(s[..., 0]), s[..., 1]], axis=-1)
    assert out.shape == (3, 4, 3)
    np.testing.assert_allclose(out, expected, atol=1e-6)
    # The network input is the features and the action, side by side (identity
    # normaliser before fitting).
    actions = jnp.ones((3, 4, 1))
    np.testing.assert_allclose(
        model.inputs(states, actions),
        np.concatenate([expected, np.ones((3, 4, 1))], axis=-1),
        atol=1e-6,
    )
    # Without a feature map the states are the features.
    plain = _ensemble(key=key, state_dim=2, action_dim=1, num_members=2, hidden=(8,))
    np.testing.assert_array_equal(plain.features(states), states)


def test_member_initialisation_is_the_pets_truncated_normal(key):
    # Weights ~ N(0, (1 / (2 sqrt(fan_in)))^2) truncated at 2 sigma, biases 0. The std
    # of a standard normal truncated to [-2, 2] is 0.8796 (closed form below).
    member = Member(64, 3, (256,), key=key)
    phi = math.exp(-2.0) / math.sqrt(2 * math.pi)  # density at 2
    mass = math.erf(2.0 / math.sqrt(2.0))  # P(|z| < 2)
    trunc_std = math.sqrt(1.0 - 2 * 2.0 * phi / mass)
    for w, b, fan_in in zip(member.weights, member.biases, (64, 256), strict=True):
        sigma = 1.0 / (2.0 * math.sqrt(fan_in))
        w = np.asarray(w, np.float64)
        # The sample std of n draws has a relative error of about 1 / sqrt(2 n):
        # 4 of those (64 x 256 draws: 2 %; 256 x 6: 7 %), the bound exact.
        rtol = 4.0 / math.sqrt(2 * w.size)
        np.testing.assert_allclose(w.std(), sigma * trunc_std, rtol=rtol)
        assert np.abs(w).max() <= 2.0 * sigma + 1e-7
        np.testing.assert_array_equal(b, 0.0)


def test_bfloat16_planning_cost_is_within_two_percent_of_float32(key):
    # PETS (CEM, 5 iterations) on a random 5-member ensemble (expectation, so that a
    # plan's cost is deterministic), cost -10 v + 0.1 |a|^2 of the predicted state;
    # each plan is scored under the float32 model. Tolerance: the bfloat16 plan's
    # improvement over random sequences (their mean cost) is within 2 % of the
    # float32 plan's.
    from vimpc.planners.presets import pets

    model = _ensemble(
        key=key, state_dim=18, action_dim=6, hidden=(64, 64), propagation="expectation"
    )
    planner = pets(horizon=10, action_dim=6, num_samples=200, num_iterations=5)
    start = 0.1 * jax.random.normal(jax.random.fold_in(key, 1), (18,))
    randoms = jax.random.uniform(jax.random.fold_in(key, 2), (200, 10, 6), minval=-1.0)

    def cost(state, action, next_state):
        del state
        return -10.0 * next_state[8] + 0.1 * jnp.sum(action**2)

    def problem(m):
        return ModelProblem(model=m, state=start, cost_fn=cost, action_dim=6)

    @eqx.filter_jit
    def plan_and_score(m):
        controls, _, _ = planner.plan(key, planner.init(None), problem(m))
        scores = problem(model).evaluate(
            key, jnp.concatenate([controls[None], randoms])
        )
        return scores[0, 0], scores[1:, 0].mean()

    full, baseline = (float(c) for c in plan_and_score(model))
    half, _ = (float(c) for c in plan_and_score(model.with_matmul_dtype("bfloat16")))
    assert full < baseline
    assert abs((baseline - half) - (baseline - full)) <= 0.02 * (baseline - full)


# -- gaps found by the full mutation run of models/ensemble.py (docs/testing.md) -------


def test_constructor_defaults_and_options_reach_the_ensemble(key):
    # Table 4's five members and a stochastic TS1 ensemble by default; every option
    # given to ensemble() is the model's.
    params = inspect.signature(_ensemble).parameters
    assert params["num_members"].default == 5
    assert params["deterministic"].default is False
    model = _ensemble(key=key, state_dim=2, action_dim=1, hidden=(4,))
    assert model.num_members == 5 and model.deterministic is False
    assert model.propagation == "ts1" and model.matmul_dtype == "float32"
    given = _ensemble(
        key=key,
        state_dim=2,
        action_dim=1,
        hidden=(4,),
        deterministic=True,
        matmul_dtype="bfloat16",
    )
    assert given.deterministic is True and given.matmul_dtype == "bfloat16"
    # with_propagation keeps the noise setting unless it is given.
    assert given.with_propagation("tsinf").deterministic is True
    assert given.with_propagation("tsinf", deterministic=False).deterministic is False


def test_dimension_and_width_bounds_at_their_edges(key):
    # 1 is the smallest valid state dim, action dim and hidden width; 0 of any of
    # them alone is refused.
    model = _ensemble(key=key, state_dim=1, action_dim=1, num_members=1, hidden=(1,))
    assert model.state_dim == 1 and model.members.weights[0].shape == (1, 2, 1)
    for bad in ({"state_dim": 0}, {"action_dim": 0}):
        with pytest.raises(ValueError, match="state_dim and action_dim"):
            _ensemble(key=key, **{"state_dim": 2, "action_dim": 1, **bad})
    with pytest.raises(ValueError, match="hidden widths"):
        _ensemble(key=key, state_dim=2, action_dim=1, hidden=(4, 0))


def test_tsinf_step_without_its_permutation_is_refused(key):
    model = mock_ensemble(key, "tsinf")
    states, actions = jnp.zeros((8, 2)), jnp.zeros((8, 1))
    with pytest.raises(ValueError, match="tsinf needs the permutation"):
        model.step(key, None, states, actions)


def test_ts1_step_with_biases_output_scale_and_noise_matches_numpy(key):
    # A member with non-zero biases and a non-identity output normaliser, and the
    # aleatoric noise: one TS1 step against NumPy, with the step's own permutation
    # and noise keys (split(key) -> permutation, noise).
    model = _ensemble(key=key, state_dim=2, action_dim=1, num_members=2, hidden=(6,))
    k1, k2, k3 = jax.random.split(jax.random.key(7), 3)
    biases = tuple(
        0.3 * jax.random.normal(k, b.shape)
        for k, b in zip(jax.random.split(k1, 2), model.members.biases, strict=True)
    )
    out_norm = Normalizer(
        mean=jnp.asarray([0.2, -0.1], jnp.float32), std=jnp.asarray([0.5, 2.0])
    )
    model = eqx.tree_at(
        lambda m: (m.members.biases, m.output_normalizer), model, (biases, out_norm)
    )
    rows = 6
    states = jax.random.normal(k2, (rows, 2))
    actions = jax.random.uniform(k3, (rows, 1), minval=-1.0, maxval=1.0)
    step_key = jax.random.key(11)
    got = np.asarray(jstep(model, step_key, None, states, actions))

    key_perm, key_noise = jax.random.split(step_key)
    perm = np.asarray(base_noise.permutation(key_perm, rows))
    block = rows // 2
    z = np.asarray(base_noise.normal(key_noise, (2, block, 2), jnp.float32))
    w = [np.asarray(x, np.float64) for x in model.members.weights]
    b = [np.asarray(x, np.float64) for x in model.members.biases]
    hi = np.asarray(model.members.max_logvar, np.float64)
    lo = np.asarray(model.members.min_logvar, np.float64)
    x = np.concatenate([np.asarray(states), np.asarray(actions)], 1).astype(np.float64)
    ref = np.empty((rows, 2))
    for pos, row in enumerate(perm):
        e, j = divmod(pos, block)
        h = x[row] @ w[0][e] + b[0][e]
        h = h / (1.0 + np.exp(-h))
        out = h @ w[1][e] + b[1][e]
        mean, raw = out[:2], out[2:]
        logvar = hi[e] - np.logaddexp(0.0, hi[e] - raw)  # softplus
        logvar = lo[e] + np.logaddexp(0.0, logvar - lo[e])
        mean = mean * np.asarray(out_norm.std) + np.asarray(out_norm.mean)
        logvar = logvar + 2.0 * np.log(np.asarray(out_norm.std))
        ref[row] = x[row, :2] + mean + np.exp(0.5 * logvar) * z[e, j]
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-5)
