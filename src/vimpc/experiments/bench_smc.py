"""Benchmark case ``smc_sir_pointmass_wall`` (DESIGN.md section 6).

SMCP-SIR (Piché et al. 2019, https://arxiv.org/abs/1811.00353, alg. 1) on
``pointmass_wall`` with 1500 particles (sec. 4.1) and the SMC settings tuned for it
in :mod:`vimpc.tuning` (horizon 50, temperature, proposal spread, mixture proposal,
systematic resampling). One timed unit is one MPC step: plan, shift, and the true
dynamics applied to the executed action, so that consecutive steps plan from new
states.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from vimpc.experiments.bench import Case
from vimpc.planners import build_planner
from vimpc.tasks import make_task
from vimpc.tuning import tuned_settings

NUM_PARTICLES = 1500


def smc_sir_pointmass_wall(*, repeats: int = 20) -> Case:
    """SMCP-SIR, 1500 particles, the task's SMC horizon (50), on the wall task."""
    del repeats
    task = make_task("pointmass_wall")
    planner = build_planner(
        "smc_sir",
        horizon=task.horizon,
        action_dim=task.action_dim,
        defaults=tuned_settings(task, "smc_sir"),
        overrides={"num_samples": NUM_PARTICLES},
    )
    problem = task.problem(task.initial_state(jax.random.key(0)))

    def step(key, carry):
        state, problem = carry
        key_plan, key_env = jax.random.split(key)
        controls, state, _ = planner.plan(key_plan, state, problem)
        state = planner.shift(state, 1)
        next_x = task.dynamics(key_env, problem.state, controls[0])
        return state, problem.with_state(next_x)

    def quality(carry):
        # Distance to the goal after the timed steps plus the rest of an episode.
        state, prob = carry
        run = jax.jit(step)
        for k in jax.random.split(jax.random.key(1), task.episode_length):
            state, prob = run(k, (state, prob))
        goal = jnp.asarray(task.goal, prob.state.dtype)
        return {"final_dist": float(jnp.linalg.norm(prob.state[:2] - goal))}

    carry = (planner.init(jax.random.key(0)), problem)
    extra = {
        "planner": "smc_sir",
        "N": NUM_PARTICLES,
        "H": planner.horizon,
        "nu": 2,
        "K": 1,
    }
    return Case(step, carry, NUM_PARTICLES, extra, quality)
