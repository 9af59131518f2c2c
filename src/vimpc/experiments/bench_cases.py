"""Benchmark cases of the VI-MPC family (DESIGN.md section 6).

``mppi_pointmass_*``: the double integrator ``x = (p, v)`` in R^4, ``u`` in
``[-2, 2]^2``, ``dt = 0.05``, ``p' = p + dt v + dt^2 u / 2``, ``v' = v + dt u``; cost
``||p - g||^2 + 0.1 ||v||^2 + 0.01 ||u||^2`` with ``g = (1, 1)``, start at 0, no
terminal cost; MPPI with noise std 1 per axis (0.5 in normalised units), λ = 1 on raw
costs, float32; one timed unit is one plan plus shift, the same work as one
``pytorch_mppi.MPPI.command`` call (benchmarks/peers/).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from vimpc.experiments.bench import Case
from vimpc.models.analytic import AnalyticModel
from vimpc.planners.presets import mppi_fixed_cov
from vimpc.rollout import ModelProblem

DT = 0.05
U_MAX = 2.0
GOAL = (1.0, 1.0)


def double_integrator(key, state, action):
    """One step of the benchmark double integrator; action normalised to [-1, 1]."""
    del key
    u = U_MAX * action
    p, v = state[:2], state[2:]
    return jnp.concatenate([p + DT * v + 0.5 * DT**2 * u, v + DT * u])


def double_integrator_cost(state, action, next_state):
    """``||p - g||^2 + 0.1 ||v||^2 + 0.01 ||u||^2`` of the state before the step."""
    del next_state
    u = U_MAX * action
    p, v = state[:2], state[2:]
    goal = jnp.asarray(GOAL, state.dtype)
    return jnp.sum((p - goal) ** 2) + 0.1 * jnp.sum(v**2) + 0.01 * jnp.sum(u**2)


def _mppi_case(num_samples: int, horizon: int, *, quality_check: bool = True) -> Case:
    planner = mppi_fixed_cov(
        horizon=horizon,
        action_dim=2,
        num_samples=num_samples,
        num_iterations=1,
        temperature=1.0,
        normalize=False,
        init_std=1.0 / U_MAX,
    )
    problem = ModelProblem(
        model=AnalyticModel(double_integrator),
        state=jnp.zeros(4, jnp.float32),
        cost_fn=double_integrator_cost,
        action_dim=2,
    )

    def step(key, carry):
        state, problem = carry
        controls, state, _ = planner.plan(key, state, problem)
        state = planner.shift(state, 1)
        # Closed loop on the true dynamics, so the timed work is a real MPC step.
        next_x = double_integrator(None, problem.state, controls[0])
        return state, problem.with_state(next_x)

    def quality(carry):
        # Distance to the goal after the timed closed-loop steps plus a 100-step run.
        state, prob = carry
        run = jax.jit(step)
        for k in jax.random.split(jax.random.key(1), 100):
            state, prob = run(k, (state, prob))
        dist = jnp.linalg.norm(prob.state[:2] - jnp.asarray(GOAL))
        return {"final_dist": float(dist)}

    carry = (planner.init(jax.random.key(0)), problem)
    extra = {"planner": "mppi", "N": num_samples, "H": horizon, "nu": 2, "K": 1}
    return Case(step, carry, num_samples, extra, quality if quality_check else None)


def mppi_pointmass_k1000_h30(*, repeats: int = 20) -> Case:
    """MPPI, 1000 samples, horizon 30."""
    del repeats
    return _mppi_case(1000, 30)


def mppi_pointmass_k4096_h64(*, repeats: int = 20) -> Case:
    """MPPI, 4096 samples, horizon 64."""
    del repeats
    return _mppi_case(4096, 64)
