"""SIR over several depths with a non-constant value against a NumPy reference.

The reference runs alg. 1 of Piché et al. 2019 forward in float64 with whole
histories copied at every resampling (the library instead records ancestor indices
and traces them back), the weight update of eq. (3.3) with ``V(s')`` and ``V(s)`` of
each particle's own (resampled) state, and the final draw of lines 10-13. Only the
random numbers come from JAX (the same keys as ``smc_particles``): the proposal's raw
actions, which do not depend on the state for an isotropic proposal, and the uniform
positions of each resampling.
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc.planners.proposals import FunctionValue, GaussianProposal
from vimpc.planners.smc import smc_particles

N, H, NU = 32, 5, 2
GOAL = np.array([0.8, -0.4])
CENTRE = np.array([0.3, 0.5])
STD = 0.6


class PlaneProblem(eqx.Module):
    """``s' = s + 0.2 a`` in the plane, cost ``||s' - goal||^2``, terminal ``3 ||s - goal||^2``."""

    state: jax.Array

    def init_step(self, key, num_rows):
        return None

    def step(self, key, step_state, states, actions):
        del key, step_state
        nxt = states + 0.2 * actions
        return nxt, jnp.sum((nxt - jnp.asarray(GOAL, nxt.dtype)[None]) ** 2, axis=-1)

    def terminal_fn(self, state):
        return 3.0 * jnp.sum((state - jnp.asarray(GOAL, state.dtype)) ** 2)


def value_fn(state):
    """A value that changes along every route: ``V(s) = -2 ||s - centre||^2``."""
    return -2.0 * jnp.sum((state - jnp.asarray(CENTRE, state.dtype)) ** 2)


def np_value(states):
    return -2.0 * np.sum((states - CENTRE) ** 2, axis=-1)


def np_normalize(log_w):
    top = np.max(log_w)
    return log_w - (top + math.log(np.sum(np.exp(log_w - top))))


def np_resample(log_w, positions):
    cdf = np.cumsum(np.exp(np_normalize(log_w)))
    cdf[-1] = np.inf
    return np.searchsorted(cdf, positions, side="right")


def positions_for(key, method):
    if method == "multinomial":
        return np.asarray(jax.random.uniform(key, (N,)), np.float64)
    offset = float(jax.random.uniform(key, ()))
    return (np.arange(N) + offset) / N


def np_sir(key, *, temperature, method, ess_threshold, start):
    """Alg. 1 with a value, forward with copied histories, in float64."""
    proposal = GaussianProposal(STD, truncate=False)
    key_steps, key_draw = jax.random.split(key)
    states = np.tile(start, (N, 1))
    log_w = np.full(N, -math.log(N))
    cum_cost = np.zeros(N)
    v_now = np_value(states)
    actions_hist = np.zeros((N, 0, NU))
    states_hist = states[:, None].copy()
    ess_per_depth = []
    for t, key_t in enumerate(jax.random.split(key_steps, H)):
        key_prop, _, key_res = jax.random.split(key_t, 3)
        raw, _ = proposal.sample(
            key_prop, jnp.zeros((N, 2)), jnp.zeros((NU,), jnp.float32)
        )
        raw = np.asarray(raw, np.float64)
        log_q = np.sum(
            -0.5 * (raw / STD) ** 2 - math.log(STD) - 0.5 * math.log(2 * math.pi),
            axis=-1,
        )
        actions = np.clip(raw, -1.0, 1.0)
        nxt = states + 0.2 * actions
        cost = np.sum((nxt - GOAL) ** 2, axis=-1)
        if t == H - 1:
            cost = cost + 3.0 * np.sum((nxt - GOAL) ** 2, axis=-1)
        v_next = np_value(nxt)
        log_w = np_normalize(log_w - cost / temperature - log_q + v_next - v_now)
        ess = 1.0 / np.sum(np.exp(log_w) ** 2)
        ess_per_depth.append(ess)
        cum_cost = cum_cost + cost
        actions_hist = np.concatenate([actions_hist, actions[:, None]], axis=1)
        states_hist = np.concatenate([states_hist, nxt[:, None]], axis=1)
        resample_now = t < H - 1 and (ess_threshold is None or ess < ess_threshold * N)
        if resample_now:
            anc = np_resample(log_w, positions_for(key_res, method))
            nxt, cum_cost, v_next = nxt[anc], cum_cost[anc], v_next[anc]
            actions_hist, states_hist = actions_hist[anc], states_hist[anc]
            log_w = np.full(N, -math.log(N))
        states, v_now = nxt, v_next
    key_res, key_pick = jax.random.split(key_draw)
    final = np_resample(log_w, positions_for(key_res, method))
    index = int(final[int(jax.random.randint(key_pick, (), 0, N))])
    return dict(
        actions=actions_hist,
        states=states_hist,
        costs=cum_cost,
        log_weights=log_w,
        ess_per_depth=np.array(ess_per_depth),
        index=index,
    )


@pytest.mark.parametrize(
    "method, ess_threshold",
    [("multinomial", None), ("systematic", None), ("multinomial", 0.6)],
)
def test_sir_with_a_value_matches_numpy(method, ess_threshold):
    start = np.array([-0.2, 0.1])
    temperature = 0.5
    key = jax.random.key(21)
    parts = jax.jit(
        lambda k: smc_particles(
            k,
            PlaneProblem(jnp.asarray(start, jnp.float32)),
            proposal=GaussianProposal(STD, truncate=False),
            value=FunctionValue(value_fn),
            nominal=jnp.zeros((H, NU), jnp.float32),
            num_samples=N,
            temperature=temperature,
            resampling=method,
            ess_threshold=ess_threshold,
        )
    )(key)
    ref = np_sir(
        key,
        temperature=temperature,
        method=method,
        ess_threshold=ess_threshold,
        start=start,
    )
    # The weights are far from uniform at every depth, so resampling really selects
    # (the ESS drops well below N) and the value differences matter.
    assert ref["ess_per_depth"].min() < 0.8 * N
    # float32 against float64 over 5 depths: 1e-4 on log-weights and ESS of ~10-30
    # (2e-3 relative), 1e-5 on states and actions (copies, not sums).
    np.testing.assert_allclose(parts.ess_per_depth, ref["ess_per_depth"], rtol=2e-3)
    np.testing.assert_allclose(parts.log_weights, ref["log_weights"], atol=1e-4)
    np.testing.assert_allclose(parts.costs, ref["costs"], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(parts.actions, ref["actions"], atol=1e-5)
    np.testing.assert_allclose(parts.states, ref["states"], atol=1e-5)
    assert int(parts.index) == ref["index"]


def test_sir_reference_sees_the_value_of_the_resampled_states():
    """Without re-indexing V after resampling the weights differ: the test can fail."""
    start = np.array([-0.2, 0.1])
    key = jax.random.key(21)
    ref = np_sir(
        key, temperature=0.5, method="multinomial", ess_threshold=None, start=start
    )
    parts = smc_particles(
        key,
        PlaneProblem(jnp.asarray(start, jnp.float32)),
        proposal=GaussianProposal(STD, truncate=False),
        value=FunctionValue(value_fn),
        nominal=jnp.zeros((H, NU), jnp.float32),
        num_samples=N,
        temperature=0.5,
        resampling="multinomial",
    )
    # The last depth's V(s_t) term of the drawn survivors differs between particles
    # whose ancestors were resampled: its spread is far above the tolerance above.
    v_prev = np_value(ref["states"][:, -2])
    assert np.ptp(v_prev) > 1e-2
    np.testing.assert_allclose(parts.log_weights, ref["log_weights"], atol=1e-4)
