"""Contract tests over every entry of the PLANNERS registry (STYLE.md section 7)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc.planners import PLANNERS, SamplingState, accepted_kwargs, build_planner
from vimpc.tasks import make_task
from vimpc.tuning import tuned_settings
from vimpc.types import PlanInfo

H = 6
SMALL = {
    "num_samples": 24,
    "num_iterations": 2,
    "num_particles": 3,
    "samples_per_particle": 24,
    "warmstart_iterations": 2,
    "num_components": 3,
}
NAMES = sorted(PLANNERS)
# Planners that draw no samples on a deterministic problem (SV-TrajOpt: gradient
# descent from the prior's particles), so a new key need not change their output.
DETERMINISTIC = {"svtrajopt"}


def make(name, **extra):
    task = make_task("pointmass_obstacles")
    # Only the settings that the planner has (SMC has no iterations, for example).
    accepted = accepted_kwargs(PLANNERS[name])
    small = {k: v for k, v in {**SMALL, **extra}.items() if k in accepted}
    planner = build_planner(
        name,
        horizon=H,
        action_dim=task.action_dim,
        defaults=tuned_settings(task, name),
        overrides=small,
    )
    problem = task.problem(task.initial_state(jax.random.key(0)))
    return task, planner, problem


def tree_allclose(a, b, **kw):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), **kw)


@pytest.fixture(scope="module", params=NAMES)
def setup(request):
    name = request.param
    task, planner, problem = make(name)
    plan = jax.jit(planner.plan)
    state = planner.init(jax.random.key(1))
    out = plan(jax.random.key(2), state, problem)
    return name, task, planner, problem, plan, state, out


def test_shapes_dtypes_finite_bounds(setup):
    _, task, planner, _, _, _, (controls, new_state, info) = setup
    assert controls.shape == (H, task.action_dim) and controls.dtype == jnp.float32
    assert isinstance(info, PlanInfo)
    assert info.costs.ndim == 1 and info.log_weights.shape == info.costs.shape
    for field in ("ess", "best_cost", "mean_cost", "num_finite"):
        assert getattr(info, field).shape == ()
    assert info.component_weights.ndim == 1 and info.ess_per_depth.ndim == 1
    assert np.all(np.isfinite(np.asarray(controls)))
    assert np.all(np.abs(np.asarray(controls)) <= 1.0)
    assert np.isfinite(float(info.best_cost)) and int(info.num_finite) > 0
    assert jax.tree.structure(new_state) == jax.tree.structure(setup[5])
    for a, b in zip(jax.tree.leaves(new_state), jax.tree.leaves(setup[5]), strict=True):
        assert a.shape == b.shape and a.dtype == b.dtype


# Eager runs of these planners take 6-21 s each on 2 cores; the default suite keeps the
# jit-versus-eager check for a cheaper planner of each family (mppi, prop_cem, pets,
# svmpc_plc, smc_sis, ...) and the slow suite runs it for these.
EAGER_SLOW = ("svtrajopt", "svmpc", "cem", "cmaes", "smc_sir", "paets")


@pytest.mark.parametrize(
    "setup", [n for n in NAMES if n not in EAGER_SLOW], indirect=True
)
def test_jit_equals_no_jit(setup):
    _check_jit_equals_no_jit(setup)


@pytest.mark.slow
@pytest.mark.parametrize("setup", [n for n in NAMES if n in EAGER_SLOW], indirect=True)
def test_jit_equals_no_jit_slow_planners(setup):
    _check_jit_equals_no_jit(setup)


def _check_jit_equals_no_jit(setup):
    _, _, planner, problem, _, state, (controls, new_state, _) = setup
    with jax.disable_jit():
        controls_nojit, state_nojit, _ = planner.plan(jax.random.key(2), state, problem)
    # Tolerance: XLA fuses float32 reductions differently with and without jit.
    np.testing.assert_allclose(controls, controls_nojit, atol=1e-5, rtol=1e-5)


def test_same_key_same_result_other_key_other_samples(setup):
    name, _, _, problem, plan, state, (controls, _, info) = setup
    again, _, info_again = plan(jax.random.key(2), state, problem)
    np.testing.assert_array_equal(np.asarray(controls), np.asarray(again))
    np.testing.assert_array_equal(np.asarray(info.costs), np.asarray(info_again.costs))
    if name in DETERMINISTIC:
        return
    _, _, info_other = plan(jax.random.key(3), state, problem)
    assert not np.array_equal(np.asarray(info.costs), np.asarray(info_other.costs))


def test_second_call_compiles_nothing(setup):
    _, task, planner, problem, _, state, _ = setup
    plan = jax.jit(planner.plan)
    plan(jax.random.key(4), state, problem)
    # A new key, state values and start state must reuse the compiled plan.
    moved = problem.with_state(
        problem.state + jnp.asarray([0.05, 0.0, 0.0], jnp.float32)
    )
    _, new_state, _ = plan(jax.random.key(5), state, moved)
    plan(jax.random.key(6), new_state, moved)
    assert plan._cache_size() == 1


def test_runs_in_scan_and_vmap(setup):
    _, _, planner, problem, _, state, _ = setup

    def closed_loop(key):
        def body(s, k):
            controls, s, info = planner.plan(k, s, problem)
            return planner.shift(s, 1), controls[0]

        return jax.lax.scan(body, state, jax.random.split(key, 2))[1]

    actions = jax.jit(jax.vmap(closed_loop))(jax.random.split(jax.random.key(7), 3))
    assert actions.shape == (3, 2, 2) and np.all(np.isfinite(np.asarray(actions)))


def test_shift_semantics(setup):
    _, _, planner, _, _, _, (_, new_state, _) = setup
    tree_allclose(planner.shift(new_state, 0), new_state)
    full = planner.shift(new_state, H)
    # After shifting by H only fill is left, and fill is invariant under more shifts.
    tree_allclose(planner.shift(full, 1), full, atol=1e-6)


def test_posterior_shapes(setup):
    _, task, planner, _, _, _, (_, new_state, _) = setup
    controls, log_w = planner.posterior(jax.random.key(8), new_state, 5)
    assert controls.shape == (5, H, task.action_dim) and log_w.shape == (5,)
    np.testing.assert_allclose(float(jax.nn.logsumexp(log_w)), 0.0, atol=1e-5)


def test_components_are_weighted_sequences_in_bounds(setup):
    # Every registered planner summarises its posterior by components (K >= 1).
    _, task, planner, _, _, _, (_, new_state, _) = setup
    assert planner.components is not None
    means, weights = jax.jit(planner.components)(new_state)
    assert means.ndim == 3 and means.shape[1:] == (H, task.action_dim)
    assert weights.shape == (means.shape[0],) and means.dtype == jnp.float32
    assert np.all(np.abs(np.asarray(means)) <= 1.0)
    assert np.all(np.asarray(weights) >= 0.0)
    # Weights are exp of normalised log-weights (float32).
    np.testing.assert_allclose(float(weights.sum()), 1.0, rtol=1e-5)


@pytest.mark.parametrize("name", NAMES)
def test_two_iterations_equal_two_chained_plans(name):
    _, planner2, problem = make(name, num_iterations=2)
    state = planner2.init(jax.random.key(1))
    if not isinstance(state, SamplingState):
        pytest.skip("iteration chaining is defined for the sampling (VI-MPC) planners")
    _, planner1, _ = make(name, num_iterations=1)
    key = jax.random.key(9)
    controls2, state2, _ = jax.jit(planner2.plan)(key, state, problem)
    # plan derives iteration keys by chaining: key_{j+1} = split(key_j)[0].
    _, mid, _ = jax.jit(planner1.plan)(key, state, problem)
    controls1, state1, _ = jax.jit(planner1.plan)(
        jax.random.split(key)[0], mid, problem
    )
    # Tolerance: the step counter differs (two plans count two steps), the rest matches.
    np.testing.assert_allclose(controls1, controls2, atol=1e-6)
    tree_allclose(state1.dist, state2.dist, atol=1e-6)
