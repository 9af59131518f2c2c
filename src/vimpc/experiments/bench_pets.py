"""Benchmark cases of PETS / PaETS planning with a probabilistic ensemble (DESIGN.md 6).

Okada & Taniguchi 2019 (https://arxiv.org/abs/1907.04202), table 4 / app. F and PETS
(Chua et al. 2018, https://arxiv.org/abs/1805.12114): an ensemble of 5 members
``24 -> 200 -> 200 -> 200 -> 200 -> 36`` (SiLU; nx = 18, nu = 6, as HalfCheetah in
table 3), TS1 propagation, CEM with 5 iterations and 10 % elites, horizon 30:

* ``pets_cem_k500_p20_h30``: 500 samples x 20 particles (the PETS/PaETS setting);
* ``pets_cem_k100_p5_h30``: 100 samples x 5 particles;
* ``paets_k500_p20_h30``: PaETS (M = 5, κ = 0.5) at the PETS setting;
* ``pets_cem_k100_p5_h30_bf16``, ``pets_cem_k500_p20_h30_bf16``: the PETS cases with
  the ensemble's matmuls in bfloat16 (float32 accumulation, ``matmul_dtype``).

One timed unit is one MPC step (plan + shift). ``flop_bound_ms`` is the ideal time
of the ensemble's matmuls alone, ``264 kFLOP x rows x H x iterations / peak``, with
the peak FLOP/s measured on this device by a large float32 matmul.
"""

from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp

from vimpc.experiments.bench import Case
from vimpc.models.ensemble import ensemble
from vimpc.planners.presets import paets, pets
from vimpc.rollout import ModelProblem

STATE_DIM = 18
ACTION_DIM = 6
HIDDEN = (200, 200, 200, 200)
NUM_MEMBERS = 5
HORIZON = 30
ITERATIONS = 5


def flop_per_row_step(
    state_dim: int = STATE_DIM, action_dim: int = ACTION_DIM, hidden=HIDDEN
) -> int:
    """Multiply-add FLOPs (2 per MAC) of one member on one row: 264 k at these sizes."""
    sizes = (state_dim + action_dim, *hidden, 2 * state_dim)
    return 2 * sum(a * b for a, b in zip(sizes[:-1], sizes[1:], strict=False))


@functools.lru_cache(maxsize=1)
def peak_flops(size: int = 2048, repeats: int = 5) -> float:
    """Measured float32 matmul FLOP/s of the default device (best of ``repeats``)."""
    a = jax.random.normal(jax.random.key(0), (size, size), jnp.float32)
    matmul = jax.jit(lambda x: x @ x)
    jax.block_until_ready(matmul(a))
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(matmul(a))
        best = min(best, time.perf_counter() - start)
    return 2.0 * size**3 / best


def bench_cost(state, action, next_state):
    """A HalfCheetah-like cost: ``-v_x + 0.1 ||a||^2`` of the predicted next state."""
    del state
    return -next_state[8] + 0.1 * jnp.sum(action**2)


def _case(
    num_samples: int,
    rollouts_per_sample: int,
    *,
    planner: str,
    horizon: int = HORIZON,
    matmul_dtype: str = "float32",
) -> Case:
    key_model, key_state = jax.random.split(jax.random.key(42))
    model = ensemble(
        key=key_model,
        state_dim=STATE_DIM,
        action_dim=ACTION_DIM,
        num_members=NUM_MEMBERS,
        hidden=HIDDEN,
        propagation="ts1",
        matmul_dtype=matmul_dtype,
    )
    factory = paets if planner == "paets" else pets
    plan = factory(
        horizon=horizon,
        action_dim=ACTION_DIM,
        num_samples=num_samples,
        num_iterations=ITERATIONS,
        elite_fraction=0.1,
    )
    problem = ModelProblem(
        model=model,
        state=0.1 * jax.random.normal(key_state, (STATE_DIM,), jnp.float32),
        cost_fn=bench_cost,
        rollouts_per_sample=rollouts_per_sample,
        action_dim=ACTION_DIM,
    )

    def step_fn(key, carry):
        state, prob = carry
        _, state, _ = plan.plan(key, state, prob)
        return plan.shift(state, 1), prob

    rows = num_samples * rollouts_per_sample
    flops = flop_per_row_step() * rows * horizon * ITERATIONS
    peak = peak_flops()
    extra = {
        "planner": planner,
        "N": num_samples,
        "P": rollouts_per_sample,
        "H": horizon,
        "nu": ACTION_DIM,
        "E": NUM_MEMBERS,
        "iterations": ITERATIONS,
        "propagation": "ts1",
        "matmul_dtype": matmul_dtype,
        "flop_per_step": flops,
        "peak_gflops": peak / 1e9,
        "flop_bound_ms": flops / peak * 1e3,
    }

    return Case(
        step_fn=step_fn,
        carry=(plan.init(jax.random.key(0)), problem),
        samples=rows,
        extra=extra,
        quality_fn=None,
    )


def pets_cem_k500_p20_h30(repeats: int = 20) -> Case:
    """PETS CEM, 500 samples x 20 particles, H = 30, 5 iterations."""
    del repeats
    return _case(500, 20, planner="pets")


def pets_cem_k100_p5_h30(repeats: int = 20) -> Case:
    """PETS CEM, 100 samples x 5 particles, H = 30, 5 iterations."""
    del repeats
    return _case(100, 5, planner="pets")


def paets_k500_p20_h30(repeats: int = 20) -> Case:
    """PaETS (M = 5, κ = 0.5), 500 samples x 20 particles, H = 30, 5 iterations."""
    del repeats
    return _case(500, 20, planner="paets")


def pets_cem_k100_p5_h30_bf16(repeats: int = 20) -> Case:
    """``pets_cem_k100_p5_h30`` with bfloat16 matmuls (float32 accumulation)."""
    del repeats
    return _case(100, 5, planner="pets", matmul_dtype="bfloat16")


def pets_cem_k500_p20_h30_bf16(repeats: int = 20) -> Case:
    """``pets_cem_k500_p20_h30`` with bfloat16 matmuls (float32 accumulation)."""
    del repeats
    return _case(500, 20, planner="pets", matmul_dtype="bfloat16")
