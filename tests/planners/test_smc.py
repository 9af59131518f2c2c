"""SMC planning (Piché et al. 2019): closed forms, limits, contracts, bad input."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc import optimality as opt
from vimpc.models.ensemble import ProbabilisticEnsemble
from vimpc.models.normalizer import Normalizer
from vimpc.planners import PLANNERS, build_planner
from vimpc.planners.proposals import (
    FunctionValue,
    GaussianProposal,
    MixtureProposal,
    PlanProposal,
    Proposal,
    UniformProposal,
    ZeroValue,
)
from vimpc.planners.smc import (
    normalized_ess,
    smc,
    smc_particles,
    smc_sir,
    smc_sis,
)
from vimpc.rollout import ModelProblem
from vimpc.tasks import make_task
from vimpc.tuning import tuned_settings
from vimpc.types import PlanInfo


class LineProblem(eqx.Module):
    """1-D integrator ``s' = s + 0.1 a``, cost ``(s' - target)^2`` (no key use)."""

    state: jax.Array
    target: float = eqx.field(static=True, default=0.3)
    constant: bool = eqx.field(static=True, default=False)

    def init_step(self, key, num_rows):
        return None

    def step(self, key, step_state, states, actions):
        del key, step_state
        nxt = states + 0.1 * actions
        cost = jnp.sum((nxt - self.target) ** 2, axis=-1)
        return nxt, (jnp.zeros_like(cost) if self.constant else cost)


class NaNProblem(LineProblem):
    def step(self, key, step_state, states, actions):
        nxt, cost = super().step(key, step_state, states, actions)
        return nxt, jnp.full_like(cost, jnp.nan)


class BadProposal(Proposal):
    def sample(self, key, states, nominal):
        actions = jnp.zeros((states.shape[0],) + nominal.shape, nominal.dtype)
        return actions, jnp.full((states.shape[0],), jnp.nan, nominal.dtype)

    def log_prob(self, states, actions, nominal):
        return jnp.full((states.shape[0],), jnp.nan, actions.dtype)


def line(target=0.3, constant=False):
    return LineProblem(jnp.zeros((1,), jnp.float32), target=target, constant=constant)


def wall_setup(name="smc_sir", num=64, horizon=8, **kw):
    task = make_task("pointmass_wall")
    planner = build_planner(
        name,
        horizon=horizon,
        action_dim=2,
        defaults=tuned_settings(task, name),
        overrides={"num_samples": num, "horizon": horizon, **kw},
    )
    return task, planner, task.problem(task.initial_state(jax.random.key(0)))


# --- effective sample size -----------------------------------------------------


def test_ess_uniform_is_n_and_one_hot_is_one():
    n = 50
    uniform = opt.normalize(jnp.zeros((n,), jnp.float32))
    np.testing.assert_allclose(float(opt.effective_sample_size(uniform)), n, rtol=1e-5)
    one_hot = opt.normalize(jnp.full((n,), -jnp.inf, jnp.float32).at[7].set(0.0))
    np.testing.assert_allclose(
        float(opt.effective_sample_size(one_hot)), 1.0, rtol=1e-6
    )
    # App. A.8: uniform weights at every depth give a normalised ESS of 1.
    np.testing.assert_allclose(
        float(normalized_ess(jnp.full((5,), float(n)), n)), 1.0, rtol=1e-6
    )
    # Geometric mean of ESS_i / N: (1 * 1/4)^(1/2) = 1/2.
    ess = jnp.asarray([n, n / 4], jnp.float32)
    np.testing.assert_allclose(float(normalized_ess(ess, n)), 0.5, rtol=1e-6)


def test_planner_ess_is_n_when_weights_stay_uniform():
    # Constant costs, uniform proposal, V = 0: every increment of eq. (3.3) is equal.
    planner = smc_sis(horizon=4, action_dim=1, num_samples=32, proposal="uniform")
    _, _, info = planner.plan(
        jax.random.key(0), planner.init(jax.random.key(1)), line(constant=True)
    )
    np.testing.assert_allclose(np.asarray(info.ess_per_depth), 32.0, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(info.log_weights), -math.log(32), atol=1e-6)


# --- closed forms and limits ---------------------------------------------------


@pytest.mark.parametrize("name", ["smc_sir", "smc_sis"])
@pytest.mark.parametrize("temperature", [0.05, 1.0])
def test_horizon_one_weights_are_softmax_of_tempered_rewards(name, temperature):
    # H = 1, V = 0, uniform proposal: eq. (3.3) gives w ∝ exp(-cost / temperature).
    planner = PLANNERS[name](
        horizon=1,
        action_dim=1,
        num_samples=256,
        temperature=temperature,
        proposal="uniform",
    )
    state = planner.init(jax.random.key(0))
    _, state, info = planner.plan(jax.random.key(1), state, line())
    actions = np.asarray(state.particles[:, 0, 0], np.float64)
    cost = (0.1 * actions - 0.3) ** 2
    logits = -cost / temperature
    expected = logits - np.log(np.sum(np.exp(logits - logits.max()))) - logits.max()
    np.testing.assert_allclose(np.asarray(info.log_weights), expected, atol=2e-5)
    np.testing.assert_allclose(np.asarray(info.costs), cost, rtol=1e-5, atol=1e-7)


def test_value_enters_as_in_eq_3_3():
    # H = 1, uniform proposal: w ∝ exp(-cost / T + V(s') - V(s0)); V(s) = 5 s.
    value = FunctionValue(lambda s: 5.0 * s[0])
    planner = smc_sis(
        horizon=1, action_dim=1, num_samples=128, proposal="uniform", value=value
    )
    _, state, info = planner.plan(
        jax.random.key(0), planner.init(jax.random.key(1)), line()
    )
    actions = np.asarray(state.particles[:, 0, 0], np.float64)
    logits = -((0.1 * actions - 0.3) ** 2) + 5.0 * 0.1 * actions
    expected = logits - np.log(np.sum(np.exp(logits)))
    np.testing.assert_allclose(np.asarray(info.log_weights), expected, atol=2e-5)
    # A constant V changes nothing (the one-sample estimates cancel).
    const = smc_sis(
        horizon=3,
        action_dim=1,
        num_samples=64,
        value=FunctionValue(lambda s: 7.0 + 0.0 * s[0]),
    )
    base = smc_sis(horizon=3, action_dim=1, num_samples=64)
    out_c = const.plan(jax.random.key(2), const.init(None), line())
    out_b = base.plan(jax.random.key(2), base.init(None), line())
    np.testing.assert_allclose(out_c[2].log_weights, out_b[2].log_weights, atol=1e-5)


def test_sis_weights_are_whole_trajectory_importance_weights():
    # SIS with a Gaussian proposal: log w = sum_t (-cost_t / T - log q(a_t)) + const.
    horizon, temperature, std = 3, 0.5, 0.4
    proposal = GaussianProposal(std, truncate=False)
    parts = smc_particles(
        jax.random.key(4),
        line(),
        proposal=proposal,
        value=ZeroValue(),
        nominal=jnp.zeros((horizon, 1), jnp.float32),
        num_samples=200,
        temperature=temperature,
        resampling=None,
    )
    a = np.asarray(parts.actions[..., 0], np.float64)  # [N, H], within [-1, 1] already
    raw_ok = np.all(
        np.abs(a) < 1.0, axis=1
    )  # clipped samples change the executed action
    s = np.cumsum(0.1 * a, axis=1)
    cost = np.sum((s - 0.3) ** 2, axis=1)
    log_q = np.sum(
        -0.5 * (a / std) ** 2 - math.log(std) - 0.5 * math.log(2 * math.pi), axis=1
    )
    logits = -cost / temperature - log_q
    expected = logits - np.log(np.sum(np.exp(logits - logits.max()))) - logits.max()
    got = np.asarray(parts.log_weights, np.float64)
    # Compare relative weights on the unclipped particles (a constant offset is free).
    diff = (got - expected)[raw_ok]
    assert raw_ok.sum() > 150
    np.testing.assert_allclose(diff - diff.mean(), 0.0, atol=1e-4)
    np.testing.assert_allclose(np.asarray(parts.costs), cost, rtol=1e-5)


def test_sir_and_sis_agree_when_weights_stay_uniform():
    # Constant costs and a uniform proposal keep the weights uniform; systematic
    # resampling of uniform weights is the identity, so SIR keeps SIS's particles.
    kw = dict(horizon=5, action_dim=1, num_samples=64, proposal="uniform")
    sir = smc_sir(resampling="systematic", **kw)
    sis = smc_sis(**kw)
    problem = line(constant=True)
    _, s_sir, i_sir = sir.plan(jax.random.key(5), sir.init(None), problem)
    _, s_sis, i_sis = sis.plan(jax.random.key(5), sis.init(None), problem)
    np.testing.assert_array_equal(
        np.asarray(s_sir.particles), np.asarray(s_sis.particles)
    )
    np.testing.assert_allclose(
        np.asarray(i_sir.log_weights), np.asarray(i_sis.log_weights)
    )
    np.testing.assert_allclose(
        np.asarray(i_sir.ess_per_depth), np.asarray(i_sis.ess_per_depth)
    )


def _sweep(key, problem, **kw):
    return smc_particles(
        key,
        problem,
        proposal=GaussianProposal(0.5),
        value=ZeroValue(),
        nominal=jnp.zeros((6, 1), jnp.float32),
        num_samples=128,
        temperature=0.05,
        **kw,
    )


def test_adaptive_resampling_limits():
    # ESS < 1e-9 N never happens: adaptive SIR is SIS (same particles, weights, ESS);
    # ESS < N always holds for non-uniform weights: it is SIR of alg. 1.
    key, problem = jax.random.key(11), line()
    never = _sweep(key, problem, resampling="systematic", ess_threshold=1e-9)
    sis = _sweep(key, problem, resampling=None)
    for got, want in zip(never[:5], sis[:5], strict=True):
        np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-6)
    always = _sweep(key, problem, resampling="multinomial", ess_threshold=1.0)
    sir = _sweep(key, problem, resampling="multinomial")
    assert np.all(np.asarray(sir.ess_per_depth) < 128)
    for got, want in zip(always, sir, strict=True):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


def test_adaptive_resampling_keeps_weights_between_resamplings():
    # With a middle threshold some depths resample and some do not; the final weights
    # are then not uniform-reset and the ancestry still replays through the model.
    task, planner, problem = wall_setup(
        "smc_sir", num=128, horizon=10, temperature=0.05, ess_threshold=0.5
    )
    _, state, info = planner.plan(jax.random.key(2), planner.init(None), problem)
    ess = np.asarray(info.ess_per_depth)
    assert np.any(ess < 0.5 * 128) and np.all(np.isfinite(ess))
    states, costs = problem.rollout(jax.random.key(0), state.particles)
    assert np.all(np.isfinite(np.asarray(costs)))


@pytest.mark.parametrize("name", ["smc_sir", "smc_sis"])
def test_ancestry_is_consistent_with_the_model(name):
    # Every particle's action sequence, replayed through the model, gives its states
    # and its trajectory cost: resampling kept each ancestry intact.
    task, planner, problem = wall_setup(name, num=128, horizon=10, temperature=0.05)
    parts = smc_particles(
        jax.random.key(6),
        problem,
        proposal=GaussianProposal(0.7),
        value=ZeroValue(),
        nominal=jnp.zeros((10, 2), jnp.float32),
        num_samples=128,
        temperature=0.05,
        resampling="multinomial" if name == "smc_sir" else None,
    )
    states, costs = problem.rollout(jax.random.key(7), parts.actions)
    np.testing.assert_allclose(
        np.asarray(states[:, 0]), np.asarray(parts.states), atol=1e-6
    )
    np.testing.assert_allclose(
        np.asarray(costs[:, 0]), np.asarray(parts.costs), rtol=1e-5, atol=1e-6
    )
    if name == "smc_sir":
        # Resampling duplicated ancestries: fewer distinct first actions than particles.
        assert len(np.unique(np.asarray(parts.actions[:, 0, 0]))) < 128


class ShiftMember(eqx.Module):
    """A mock member: ``delta = member_id + 1`` in every state dim, no noise."""

    member_id: jax.Array

    def __call__(self, x):
        mean = jnp.broadcast_to(self.member_id + 1.0, (x.shape[0], 1))
        return mean.astype(jnp.float32), jnp.full((x.shape[0], 1), -60.0, jnp.float32)


def test_tsinf_particle_keeps_its_member_through_resampling():
    # Two deterministic members that differ (+1 and +2 per step): under TS-infinity
    # every SIR particle's traced-back trajectory must move by one member's step at
    # every depth, however often resampling duplicated or dropped its ancestors.
    model = ProbabilisticEnsemble(
        members=ShiftMember(jnp.arange(2, dtype=jnp.float32)),
        normalizer=Normalizer.identity(2),
        output_normalizer=Normalizer.identity(1),
        state_dim=1,
        action_dim=1,
        num_members=2,
        propagation="tsinf",
        deterministic=True,
    )
    problem = ModelProblem(
        model=model,
        state=jnp.zeros((1,), jnp.float32),
        # Costs of the actions alone: neither member is favoured, both survive.
        cost_fn=lambda s, a, n: jnp.sum(a**2),
        action_dim=1,
    )
    sweep = jax.jit(
        lambda key: smc_particles(
            key,
            problem,
            proposal=GaussianProposal(0.5),
            value=ZeroValue(),
            nominal=jnp.zeros((6, 1), jnp.float32),
            num_samples=16,
            resampling="multinomial",
        )
    )
    parts = sweep(jax.random.key(1))
    steps = np.diff(np.asarray(parts.states)[:, :, 0], axis=1)  # [N, H]
    np.testing.assert_array_equal(steps, np.repeat(steps[:, :1], 6, axis=1))
    assert set(np.unique(steps).tolist()) == {1.0, 2.0}
    # Resampling did act: ancestries were duplicated.
    assert len(np.unique(np.asarray(parts.actions[:, 0, 0]))) < 16


def test_sir_concentrates_sis_degenerates():
    # On the wall with a sharp temperature SIS's weights collapse, SIR's stay spread.
    _, sir, problem = wall_setup(
        "smc_sir", num=256, horizon=20, temperature=0.05, proposal="gaussian"
    )
    _, sis, _ = wall_setup(
        "smc_sis", num=256, horizon=20, temperature=0.05, proposal="gaussian"
    )
    _, _, i_sir = jax.jit(sir.plan)(jax.random.key(0), sir.init(None), problem)
    _, _, i_sis = jax.jit(sis.plan)(jax.random.key(0), sis.init(None), problem)
    assert float(i_sis.ess) < 0.1 * float(i_sir.ess)
    assert float(normalized_ess(i_sis.ess_per_depth, 256)) < float(
        normalized_ess(i_sir.ess_per_depth, 256)
    )
    # SIS's ESS can only fall with depth (weights are multiplied, never reset) while
    # the step-wise increments of SIR keep it well above 1.
    assert float(i_sis.ess_per_depth[-1]) <= float(i_sis.ess_per_depth[0]) + 1e-3
    assert float(jnp.min(i_sir.ess_per_depth)) > 5.0


# --- proposals -----------------------------------------------------------------


@pytest.mark.parametrize("mean", [0.0, 0.8])
def test_truncated_gaussian_density_integrates_to_one(mean):
    proposal = GaussianProposal(0.5, mean)
    grid = jnp.linspace(-1.0, 1.0, 4001, dtype=jnp.float32)[:, None]
    density = np.exp(
        np.asarray(
            proposal.log_prob(grid, grid, jnp.zeros((1,), jnp.float32)), np.float64
        )
    )
    # Trapezoid rule on 4001 points: error far below 1e-4 for this smooth density.
    np.testing.assert_allclose(np.trapezoid(density, dx=2.0 / 4000), 1.0, atol=1e-4)


def test_proposals_sample_in_bounds_with_matching_log_prob():
    states = jnp.zeros((4000, 3), jnp.float32)
    nominal = jnp.asarray([0.6, -0.9], jnp.float32)
    proposals = {
        "gaussian": GaussianProposal(0.5),
        "plan": PlanProposal(0.3),
        "uniform": UniformProposal(),
        "mixture": MixtureProposal((PlanProposal(0.2), UniformProposal()), (0.7, 0.3)),
    }
    for name, proposal in proposals.items():
        actions, log_prob = proposal.sample(jax.random.key(0), states, nominal)
        assert actions.shape == (4000, 2) and log_prob.shape == (4000,), name
        assert np.all(np.abs(np.asarray(actions)) <= 1.0), name
        np.testing.assert_allclose(
            np.asarray(log_prob),
            np.asarray(proposal.log_prob(states, actions, nominal)),
            atol=1e-5,
        )
    # The plan proposal is centred on the nominal (inside the box: mean within MC error
    # of a truncated normal, whose mean is pulled towards 0 near a bound).
    actions, _ = PlanProposal(0.05).sample(
        jax.random.key(1), states, jnp.asarray([0.3, -0.2])
    )
    np.testing.assert_allclose(np.asarray(actions).mean(0), [0.3, -0.2], atol=0.01)
    # Mixture density is the weighted sum of the components' densities.
    mix = proposals["mixture"]
    a = jnp.asarray([[0.5, -0.8], [-0.5, 0.5]], jnp.float32)
    s = states[:2]
    manual = np.log(
        0.7 * np.exp(np.asarray(PlanProposal(0.2).log_prob(s, a, nominal)))
        + 0.3 * np.exp(np.asarray(UniformProposal().log_prob(s, a, nominal)))
    )
    np.testing.assert_allclose(
        np.asarray(mix.log_prob(s, a, nominal)), manual, rtol=1e-5
    )


@pytest.mark.parametrize("truncate", [True, False])
def test_gaussian_mixture_draws_one_component_per_particle(truncate):
    # The fast path of a mixture of normals: each particle's component is chosen by
    # one uniform against the mixture's CDF, then one draw from that component only,
    # the inverse-CDF draw of jax.random.truncated_normal with that component's
    # bounds (the same numbers, to float32 rounding).
    num = 20000
    states = jnp.zeros((num, 3), jnp.float32)
    nominal = jnp.asarray([0.6, -0.9], jnp.float32)
    mix = MixtureProposal(
        (
            PlanProposal(0.3, truncate=truncate),
            GaussianProposal(0.8, truncate=truncate),
        ),
        (0.25, 0.75),
    )
    key = jax.random.key(3)
    actions, log_prob = jax.jit(lambda k, s, n: mix.sample(k, s, n))(
        key, states, nominal
    )
    key_pick, key_draw = jax.random.split(key)
    pick = np.asarray(jax.random.uniform(key_pick, (num,)) >= 0.25)
    # 5 standard errors of the share of component 0.
    assert abs((~pick).mean() - 0.25) < 5 * math.sqrt(0.25 * 0.75 / num)
    mean = jnp.where(pick[:, None], jnp.zeros(2), nominal)
    std = jnp.where(pick[:, None], 0.8, 0.3)
    if truncate:
        z = jax.random.truncated_normal(
            key_draw, (-1.0 - mean) / std, (1.0 - mean) / std, (num, 2)
        )
        expected = jnp.clip(mean + std * z, -1.0, 1.0)
    else:
        expected = mean + std * jax.random.normal(key_draw, (num, 2))
    np.testing.assert_allclose(np.asarray(actions), np.asarray(expected), atol=1e-6)
    np.testing.assert_allclose(
        np.asarray(log_prob),
        np.asarray(mix.log_prob(states, actions, nominal)),
        atol=1e-5,
    )


class StatefulMixture(MixtureProposal):
    """The built-in mixture, declared state-dependent: drawn depth by depth."""

    @property
    def uses_state(self):
        return True


@pytest.mark.parametrize("resampling", ["systematic", "multinomial", None])
def test_draws_made_before_the_sweep_equal_draws_made_depth_by_depth(resampling):
    # A proposal that does not use the states is drawn for every depth before the
    # sweep; the particles must be the same as when it is drawn inside the loop.
    components = (PlanProposal(0.4), GaussianProposal(0.6))
    nominal = 0.3 * jnp.ones((6, 1), jnp.float32)
    run = jax.jit(
        lambda key, proposal: smc_particles(
            key,
            line(),
            proposal=proposal,
            value=ZeroValue(),
            nominal=nominal,
            num_samples=64,
            resampling=resampling,
        )
    )
    key = jax.random.key(5)
    early = run(key, MixtureProposal(components, (0.5, 0.5)))
    late = run(key, StatefulMixture(components, (0.5, 0.5)))
    # The same random numbers and arithmetic; XLA fuses the two programs
    # differently, so floats agree to float32 rounding and the indices exactly.
    for a, b in zip(early, late, strict=True):
        if jnp.issubdtype(a.dtype, jnp.integer):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        else:
            np.testing.assert_allclose(
                np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6
            )


def test_swapping_proposal_parameters_does_not_retrace():
    # The proposal lives in the planner state: new parameters (a learned policy) reuse
    # the compiled plan.
    _, planner, problem = wall_setup("smc_sir", num=32, horizon=4, proposal="plan")
    plan = jax.jit(planner.plan)
    state = planner.init(None)
    _, _, info = plan(jax.random.key(0), state, problem)
    wider = state._replace(proposal=PlanProposal(0.9))
    _, _, info_wide = plan(jax.random.key(0), wider, problem)
    assert plan._cache_size() == 1
    assert not np.array_equal(np.asarray(info.costs), np.asarray(info_wide.costs))


# --- contracts -----------------------------------------------------------------


@pytest.mark.parametrize("name", ["smc_sir", "smc_sis"])
def test_contract(name):
    task, planner, problem = wall_setup(name, num=48, horizon=6)
    state = planner.init(jax.random.key(0))
    plan = jax.jit(planner.plan)
    controls, new_state, info = plan(jax.random.key(1), state, problem)
    assert isinstance(info, PlanInfo)
    assert controls.shape == (6, 2) and controls.dtype == jnp.float32
    assert info.costs.shape == (48,) and info.log_weights.shape == (48,)
    assert info.ess_per_depth.shape == (6,)
    assert np.all(np.abs(np.asarray(controls)) <= 1.0)
    assert int(info.num_finite) == 48
    # The returned plan is one of the particles (the drawn one) and the next nominal.
    assert np.any(
        np.all(
            np.isclose(np.asarray(new_state.particles), np.asarray(controls)),
            axis=(1, 2),
        )
    )
    np.testing.assert_array_equal(np.asarray(new_state.controls), np.asarray(controls))
    again = plan(jax.random.key(1), state, problem)
    np.testing.assert_array_equal(np.asarray(controls), np.asarray(again[0]))
    other = plan(jax.random.key(2), state, problem)
    assert not np.array_equal(np.asarray(info.costs), np.asarray(other[2].costs))
    # jit against eager: tests/planners/test_contract.py (smc_sis in the default
    # suite, smc_sir's 30 s eager run in the slow one).
    # shift: 0 is the identity; by H only fill ("last") is left.
    for a, b in zip(
        jax.tree.leaves(planner.shift(new_state, 0)),
        jax.tree.leaves(new_state),
        strict=True,
    ):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    full = planner.shift(new_state, 6)
    np.testing.assert_array_equal(
        np.asarray(full.controls), np.broadcast_to(np.asarray(controls[-1]), (6, 2))
    )
    # posterior draws particle sequences by weight.
    draws, log_w = planner.posterior(jax.random.key(3), new_state, 7)
    assert draws.shape == (7, 6, 2) and log_w.shape == (7,)
    np.testing.assert_allclose(float(jax.nn.logsumexp(log_w)), 0.0, atol=1e-6)


# --- bad input -----------------------------------------------------------------


def test_bad_arguments_raise_naming_the_value():
    with pytest.raises(ValueError, match="num_samples must be >= 1, got 0"):
        smc(horizon=3, action_dim=1, num_samples=0)
    with pytest.raises(ValueError, match="temperature must be > 0, got 0"):
        smc(horizon=3, action_dim=1, temperature=0.0)
    with pytest.raises(ValueError, match="temperature must be > 0, got -1"):
        smc_sir(horizon=3, action_dim=1, temperature=-1.0)
    with pytest.raises(ValueError, match="noise_std"):
        smc_sis(horizon=3, action_dim=1, noise_std=0.0)
    with pytest.raises(ValueError, match="resampling"):
        smc(horizon=3, action_dim=1, resampling="residual")
    with pytest.raises(ValueError, match="proposal"):
        smc(horizon=3, action_dim=1, proposal="sac")
    with pytest.raises(ValueError, match="nominal"):
        smc(horizon=3, action_dim=1).init(None, jnp.zeros((2, 1)))
    for bad in (0.0, -0.5, 1.5):
        with pytest.raises(
            ValueError, match=f"ess_threshold must be in \\(0, 1\\] or None, got {bad}"
        ):
            smc_sir(horizon=3, action_dim=1, ess_threshold=bad)


def test_non_finite_proposal_density_raises_eagerly_and_is_flagged_under_jit():
    planner = smc_sir(horizon=3, action_dim=1, num_samples=16, proposal=BadProposal())
    state = planner.init(None)
    with pytest.raises(ValueError, match="non-finite log-density"):
        planner.plan(jax.random.key(0), state, line())
    controls, _, info = jax.jit(planner.plan)(jax.random.key(0), state, line())
    assert int(info.num_finite) == 0
    assert np.all(np.isfinite(np.asarray(controls)))
    assert np.all(np.isfinite(np.asarray(info.log_weights)))


@pytest.mark.parametrize("name", ["smc_sir", "smc_sis"])
def test_all_minus_inf_weights_are_reported_not_nan(name):
    planner = PLANNERS[name](horizon=4, action_dim=1, num_samples=16)
    problem = NaNProblem(jnp.zeros((1,), jnp.float32))
    controls, state, info = jax.jit(planner.plan)(
        jax.random.key(0), planner.init(None), problem
    )
    assert int(info.num_finite) == 0
    for leaf in (
        controls,
        state.particles,
        info.log_weights,
        info.ess,
        info.ess_per_depth,
    ):
        assert np.all(np.isfinite(np.asarray(leaf)))
    np.testing.assert_allclose(np.asarray(info.log_weights), -math.log(16), atol=1e-6)
    assert np.all(np.isinf(np.asarray(info.costs)))


# --- closed loop (slow) --------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("task_name", ["pointmass_wall", "pointmass_obstacles"])
def test_closed_loop_reaches_the_goal(task_name):
    from vimpc import control

    task = make_task(task_name)
    planner = build_planner(
        "smc_sir",
        horizon=task.horizon,
        action_dim=task.action_dim,
        defaults=tuned_settings(task, "smc_sir"),
    )
    result = control.run_episodes(
        jax.random.key(0), control.make_controller(planner, task), num_episodes=10
    )
    if task_name == "pointmass_wall":
        # The wall task's goal absorbs, so arrival is success at the end.
        assert float(np.mean(np.asarray(result.success))) >= 0.9
        return
    # pointmass_obstacles has no absorbing goal: SMC draws a trajectory from the
    # posterior, and near the goal the tempered distance costs hardly differ, so the
    # point wanders around the goal after arriving (7/10 end within the radius at key
    # 0). What SMC-SIR must do is arrive: every episode comes within the radius, free
    # of collisions.
    positions = np.asarray(result.states[:, :, :2])
    dist = np.linalg.norm(positions - np.asarray(task.goal)[None, None], axis=-1)
    assert np.all(dist.min(axis=1) < task.goal_radius)
    assert np.all(np.asarray(result.states[:, -1, 2]) < 0.5)


@pytest.mark.parametrize("factory", ["smc_sir", "smc_sis"])
def test_presets_keep_the_value_they_are_given(factory):
    # The value reaches the planner's state (a mutant of smc_sir that dropped
    # value=value ran with V = 0 and survived); no plan, so no compile.
    value = FunctionValue(lambda states: -jnp.sum(states**2, axis=-1))
    planner = PLANNERS[factory](horizon=4, action_dim=2, num_samples=8, value=value)
    assert planner.init(jax.random.key(0)).value is value


def test_init_mean_is_the_nominal_of_init_and_the_fill_of_init():
    # The same meaning as in svmpc and the distributions: init without a nominal
    # starts from init_mean, and fill="init" appends it (exact: set, not sampled).
    for factory in (smc, smc_sir, smc_sis):
        planner = factory(
            horizon=4, action_dim=2, num_samples=5, init_mean=-0.25, fill="init"
        )
        state = planner.init(jax.random.key(0))
        np.testing.assert_array_equal(state.controls, -0.25)
        shifted = planner.shift(state._replace(controls=state.controls + 0.5), 1)
        np.testing.assert_array_equal(shifted.controls[:-1], 0.25)
        np.testing.assert_array_equal(shifted.controls[-1], -0.25)
        np.testing.assert_array_equal(shifted.particles[:, -1], -0.25)
        zero = factory(horizon=4, action_dim=2, num_samples=5, fill="init")
        np.testing.assert_array_equal(zero.init(jax.random.key(0)).controls, 0.0)
