"""SMCP with SAC (rl/smcp.py): the weights of eq. (3.3), the learned problem, reward.

References are NumPy computations of the closed forms: at horizon 1 with a perfect
value the SMC weight of a particle is ``exp(Q(s, a) - log pi(a | s))`` normalised,
``Q(s, a) = r(s, a) / T + V(s')`` the soft Q value of a deterministic model.
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc.models.analytic import AnalyticModel
from vimpc.models.ensemble import ensemble
from vimpc.models.train import gaussian_nll
from vimpc.planners.proposals import (
    FunctionValue,
    TanhGaussianProposal,
    UniformProposal,
    tanh_gaussian_log_prob,
)
from vimpc.planners.smc import smc_particles, smc_sir
from vimpc.rl import sac, smcp
from vimpc.rollout import ModelProblem

TEMPERATURE = 0.5
# Jitted: op-by-op dispatch of a whole sweep is slower than one compile.
_sweep = eqx.filter_jit(smc_particles)


def _dynamics(key, state, action):
    del key
    return state + 0.3 * action


def _cost(state, action, next_state):
    # r = -(s' - 1)^2 - 0.1 a^2: the best action moves the state towards 1.
    return jnp.sum((next_state - 1.0) ** 2) + 0.1 * jnp.sum(action**2)


def _value(state):
    return -2.0 * jnp.sum(state**2)


def _problem(state):
    return ModelProblem(
        model=AnalyticModel(_dynamics),
        state=state,
        cost_fn=_cost,
        action_dim=state.shape[0],
    )


def _np_soft_q(state, actions):
    """Q(s, a) = r(s, a) / T + V(s') of the deterministic model, NumPy float64."""
    next_states = state[None] + 0.3 * actions
    reward = -np.sum((next_states - 1.0) ** 2, -1) - 0.1 * np.sum(actions**2, -1)
    return reward / TEMPERATURE - 2.0 * np.sum(next_states**2, -1)


def _np_log_softmax(x):
    x = x - x.max()
    return x - np.log(np.sum(np.exp(x)))


@pytest.mark.parametrize("resampling", [None, "multinomial"])
def test_horizon_one_weights_are_the_softmax_of_soft_q_values(key, resampling):
    # A uniform proposal has a constant log-density, so the normalised weights are
    # exactly softmax(Q(s, a_n)); the subtracted V(s) cancels in the normalisation.
    # SIR's final weights are those before the last resampling (alg. 1, line 10).
    state = jnp.asarray([0.2, -0.4])
    parts = _sweep(
        key,
        _problem(state),
        proposal=UniformProposal(),
        value=FunctionValue(_value),
        nominal=jnp.zeros((1, 2)),
        num_samples=256,
        temperature=TEMPERATURE,
        resampling=resampling,
    )
    actions = np.asarray(parts.actions[:, 0], np.float64)
    want = _np_log_softmax(_np_soft_q(np.asarray(state, np.float64), actions))
    np.testing.assert_allclose(np.asarray(parts.log_weights), want, atol=1e-4)
    # The transitions the weights were computed on are the model's.
    np.testing.assert_allclose(
        np.asarray(parts.states[:, 1]), state[None] + 0.3 * actions, atol=1e-6
    )


def test_horizon_one_weights_with_the_sac_proposal_divide_by_its_density(key):
    # With SAC's squashed Gaussian: w_n ~ exp(Q(s, a_n) - log pi(a_n | s)).
    policy = sac.init(
        key, state_dim=2, action_dim=2, config=sac.SACConfig(hidden_width=8)
    ).networks.policy
    state = jnp.asarray([0.5, 0.1])
    parts = _sweep(
        jax.random.fold_in(key, 1),
        _problem(state),
        proposal=TanhGaussianProposal(policy),
        value=FunctionValue(_value),
        nominal=jnp.zeros((1, 2)),
        num_samples=128,
        temperature=TEMPERATURE,
        resampling=None,
    )
    actions = np.asarray(parts.actions[:, 0], np.float64)
    mean, log_std = (np.asarray(x, np.float64) for x in policy(state))
    u = np.arctanh(actions)
    log_pi = np.sum(
        -0.5 * ((u - mean) / np.exp(log_std)) ** 2
        - log_std
        - 0.5 * np.log(2 * np.pi)
        - np.log(1 - actions**2),
        axis=-1,
    )
    want = _np_log_softmax(_np_soft_q(np.asarray(state, np.float64), actions) - log_pi)
    # float32 weights of a 128-particle softmax; atanh near the box edge: 2e-3.
    np.testing.assert_allclose(np.asarray(parts.log_weights), want, atol=2e-3)


class _SoftOptimalPolicyProblem(eqx.Module):
    """One step whose soft Q is log pi(a | s) + V(s): pi is the optimal proposal."""

    policy: sac.TanhGaussianPolicy
    state: jax.Array

    def init_step(self, key, num_rows):
        return None

    def step(self, key, step_state, states, actions):
        # r / T = log pi(a | s) + V(s) - V(s'), with s' = s (V cancels).
        mean, log_std = jax.vmap(self.policy)(states)
        bound = 1.0 - 1e-6
        log_pi = tanh_gaussian_log_prob(
            jnp.arctanh(jnp.clip(actions, -bound, bound)), mean, log_std
        )
        return states, -TEMPERATURE * log_pi


def test_the_soft_optimal_proposal_gives_uniform_weights(key):
    # pi(a | s) = exp(Q(s, a) - V(s)) makes every increment of eq. (3.3) equal to 0:
    # ESS = N exactly (to float32 rounding of the log-densities).
    policy = sac.init(
        key, state_dim=1, action_dim=1, config=sac.SACConfig(hidden_width=8)
    ).networks.policy
    parts = _sweep(
        jax.random.fold_in(key, 2),
        _SoftOptimalPolicyProblem(policy, jnp.asarray([0.3])),
        proposal=TanhGaussianProposal(policy),
        value=FunctionValue(_value),
        nominal=jnp.zeros((1, 1)),
        num_samples=100,
        temperature=TEMPERATURE,
        resampling=None,
    )
    assert float(parts.ess_per_depth[0]) == pytest.approx(100.0, rel=1e-3)


def test_a_value_of_the_wrong_shape_is_named(key):
    planner = smc_sir(
        horizon=2,
        action_dim=2,
        num_samples=8,
        value=FunctionValue(lambda s: jnp.zeros((1,))),
    )
    state = jnp.zeros((2,))
    with pytest.raises(ValueError, match=r"value FunctionValue\(<lambda>\).*\[N=8\]"):
        planner.plan(key, planner.init(key), _problem(state))


def test_cli_value_of_the_wrong_shape_exits_2_with_one_line(capsys, tmp_path):
    from vimpc.cli import main

    source = tmp_path / "values.py"
    source.write_text(
        "import jax.numpy as jnp\n\ndef wide(state):\n    return jnp.zeros((1,))\n"
    )
    code = main(
        [
            "run",
            "--task",
            "pointmass_wall",
            "--planner",
            "smc_sir",
            "--set",
            f"value={source}:wide",
            "--out",
            str(tmp_path / "run"),
        ]
    )
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "FunctionValue(wide)" in err
    assert not (tmp_path / "run").exists()


def _tiny_reward(key, penalty=0.0):
    return smcp.reward_model(
        key=key,
        state_dim=2,
        action_low=(-2.0,),
        action_high=(2.0,),
        action_penalty=penalty,
        width=8,
        depth=1,
    )


def test_reward_penalty_is_alpha_times_the_squared_env_action(key):
    # [-2, 2] box: normalised 0.5 is 1.0 N m; alpha 0.001 -> 0.001.
    reward = _tiny_reward(key, penalty=0.001)
    assert float(reward.penalty(jnp.asarray([0.5]))) == pytest.approx(1e-3)
    assert float(reward.penalty(jnp.asarray([-3.0]))) == pytest.approx(4e-3)
    s, s2 = jnp.asarray([0.1, 0.2]), jnp.asarray([0.3, -0.1])
    total = reward(s, jnp.asarray([0.5]), s2)
    assert float(total) == pytest.approx(float(reward.learned(s, s2)) - 1e-3, abs=1e-6)


def test_learned_problem_evaluate_sums_its_steps(key):
    # Deterministic ensemble ("expectation"): a sequence's cost from evaluate equals
    # the sum of the costs of stepping it one action at a time.
    model = ensemble(
        key=key,
        state_dim=2,
        action_dim=1,
        num_members=2,
        hidden=(8,),
        propagation="expectation",
    )
    reward = _tiny_reward(jax.random.fold_in(key, 1), penalty=0.01)
    state = jnp.asarray([0.3, -0.2])
    problem = smcp.LearnedProblem(model, reward, state, 1, 1)
    controls = jax.random.uniform(key, (5, 4, 1), minval=-1.0, maxval=1.0)
    costs = eqx.filter_jit(problem.evaluate)(key, controls)

    @eqx.filter_jit
    def stepped(problem, controls):
        states = jnp.broadcast_to(problem.state, (5, 2))
        total = jnp.zeros((5,))
        for t in range(4):
            states, step_costs = problem.step(key, None, states, controls[:, t])
            total = total + step_costs
        return total

    total = stepped(problem, controls)
    assert costs.shape == (5, 1)
    np.testing.assert_allclose(np.asarray(costs[:, 0]), np.asarray(total), rtol=1e-5)


def test_model_nll_is_the_member_mean_of_the_gaussian_nll(key):
    model = ensemble(key=key, state_dim=2, action_dim=1, num_members=3, hidden=(8,))
    k1, k2, k3 = jax.random.split(jax.random.fold_in(key, 3), 3)
    states = np.asarray(jax.random.normal(k1, (7, 2)))
    actions = np.asarray(jax.random.uniform(k2, (7, 1), minval=-1.0, maxval=1.0))
    next_states = states + 0.1 * np.asarray(jax.random.normal(k3, (7, 2)))
    got = smcp.model_nll(model, states, actions, next_states, pad_to=16)
    mean, logvar = model.predict_all(jnp.asarray(states), jnp.asarray(actions))
    target = jnp.asarray(next_states - states)
    want = np.mean([float(gaussian_nll(mean[e], logvar[e], target)) for e in range(3)])
    assert got == pytest.approx(want, rel=1e-5)


def test_smc_temperature_defaults_to_the_sac_consistent_one():
    # T = b / c: then V_psi / (c T) = V_psi / b, the log backward message.
    config = smcp.SMCPConfig(sac=sac.SACConfig(reward_scale=5.0, entropy_weight=1.0))
    assert config.smc_temperature == pytest.approx(0.2)
    assert smcp.SMCPConfig(temperature=10.0).smc_temperature == 10.0
    with pytest.raises(ValueError, match="num_samples must be in"):
        smcp.SMCPConfig(num_samples=3000)
    with pytest.raises(ValueError, match="unknown setting 'bogus'"):
        smcp.apply_smcp_overrides(smcp.SMCPConfig(), ["bogus=1"])


@pytest.mark.slow
def test_smcp_loop_logs_ess_per_depth_and_model_nll(key):
    # A tiny end-to-end run on Pendulum-v1 (gymnasium): random steps, then SIR
    # episodes that plan in the learned model with the SAC proposal and value.
    config = smcp.apply_smcp_overrides(
        smcp.SMCPConfig(),
        [
            "total_steps=80",
            "random_steps=40",
            "task.episode_length=20",
            "num_samples=16",
            "horizon=3",
            "num_members=2",
            "hidden=8,8",
            "reward_width=8",
            "reward_depth=1",
            "sac.hidden_width=8",
            "sac.batch_size=16",
        ],
    )
    _, rows = smcp.train(key, config)
    mpc = [r for r in rows if r["kind"] == "mpc"]
    assert len(mpc) == 2 and rows[-1]["total_steps"] == 80
    for row in mpc:
        assert 0.0 < row["normalized_ess"] <= 1.0
        assert len(row["ess_per_depth"]) == 3
        assert math.isfinite(row["model_nll"]) and math.isfinite(row["return"])
