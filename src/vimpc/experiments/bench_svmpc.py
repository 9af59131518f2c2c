"""Bench cases of SV-MPC on planar navigation (DESIGN.md section 6).

Lambert et al., *Stein Variational Model Predictive Control*, CoRL 2020,
https://arxiv.org/abs/2011.07641, table 3.

* ``svmpc_planar_nav``: the table 3 setting, 32 particles x 8 samples, horizon 64,
  1 SVGD iteration per step (steady state: the warm start is not timed).
* ``svmpc_planar_nav_peer_setting``: the setting of the peer C++ SV-MPC figure
  (29 ms per step on 12 threads): 500 sampled sequences per iteration (taken as 4
  particles x 125 samples), 3 SVGD iterations, horizon 15.

One timed step is ``plan`` + ``shift`` from the start state.
"""

from __future__ import annotations

import jax

from vimpc.experiments.bench import Case
from vimpc.planners import build_planner
from vimpc.tasks import make_task
from vimpc.tuning import tuned_settings


def _case(name: str, horizon: int, overrides: dict) -> Case:
    task = make_task("planar_nav", horizon=horizon)
    defaults = tuned_settings(task, "svmpc")
    defaults["warmstart_iterations"] = None
    planner = build_planner(
        "svmpc", horizon=horizon, action_dim=2, defaults=defaults, overrides=overrides
    )
    problem = task.problem(task.initial_state(None))
    state = planner.init(jax.random.key(0))

    def step_fn(key, carry):
        state, problem = carry
        _, state, _ = planner.plan(key, state, problem)
        return planner.shift(state, 1), problem

    settings = {**defaults, **overrides}
    samples = settings["num_particles"] * settings["samples_per_particle"]

    def quality(carry):
        state, _ = carry
        return {"particle_weight_max": float(jax.numpy.exp(state.log_weights).max())}

    return Case(
        step_fn=step_fn,
        carry=(state, problem),
        samples=samples,
        extra={
            "planner": "svmpc",
            "task": "planar_nav",
            "N": samples,
            "K": settings["num_particles"],
            "H": horizon,
            "nu": 2,
            "iterations": settings["num_iterations"],
            "case_setting": name,
        },
        quality_fn=quality,
    )


def svmpc_planar_nav(*, repeats: int = 20) -> Case:
    """Table 3: m = 32, 8 samples each, H = 64, 1 iteration per step."""
    del repeats
    return _case(
        "table3",
        64,
        {"num_particles": 32, "samples_per_particle": 8, "num_iterations": 1},
    )


def svmpc_planar_nav_peer_setting(*, repeats: int = 20) -> Case:
    """The peer's setting: 500 samples (4 x 125), 3 SVGD iterations, H = 15."""
    del repeats
    return _case(
        "peer",
        15,
        {"num_particles": 4, "samples_per_particle": 125, "num_iterations": 3},
    )
