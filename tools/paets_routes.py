"""Routes of PaETS-style mixtures on ``pointmass_obstacles`` over seeds 0-9.

    PYTHONPATH=src python tools/paets_routes.py [KEY=VALUE ...]
    PYTHONPATH=src python tools/paets_routes.py --cli paets cem

The first form builds ``sampling_planner(mixture(...))`` from the settings below
(``opt`` CEM or MPPI, ``K`` samples, ``U`` iterations, ``E`` elite fraction,
``kappa``, ``M`` components, ``init`` noise or heading, ``minw`` the mixture's
``min_weight``, ``warm`` warm-start plans, ``reset=1`` for alg. 2, l. 12 between
them, ``temp`` MPPI's λ, ``std`` the initial spread, ``verbose=1`` for one line per
seed, ``cs`` the mixture's ``component_sampling``: ``stratified`` also weights each
component among its own samples), runs the same chain of plans as ``vimpc plan`` and prints ``routes_to_goal``
per seed. The second form calls ``vimpc plan``'s engine for each named planner with
its tuned settings and the default warm start. The figures are in docs/rules.md.
"""

from __future__ import annotations

import json
import math
import sys

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from vimpc import routes
from vimpc.distributions import mixture
from vimpc.experiments.planning import open_loop, routes_to_goal
from vimpc.planners.presets import make_transform
from vimpc.planners.sampling import sampling_planner
from vimpc.tasks import make_task

DEFAULTS = {
    "opt": "CEM",
    "K": 500,
    "U": 5,
    "E": 0.1,
    "kappa": 0.5,
    "M": 5,
    "init": "noise",
    "minw": 0.0,
    "warm": 10,
    "reset": 0,
    "temp": 0.1,
    "std": 0.5,
    "verbose": 0,
    "cs": "systematic",
}


def summary(name: str, counts: list[int]) -> str:
    """One line: the counts per seed and how many are >= 2 and == 1."""
    return (
        f"{name} routes_to_goal {counts} >=2: {sum(c >= 2 for c in counts)} "
        f"==1: {sum(c == 1 for c in counts)}"
    )


def cli(planners: list[str]) -> None:
    """``routes_to_goal`` of ``vimpc plan`` for each planner, seeds 0-9."""
    from vimpc.cli import PLAN_WARM_START

    for name in planners:
        counts = [
            open_loop("pointmass_obstacles", name, seed=s, warm_start=PLAN_WARM_START)[
                "routes_to_goal"
            ]
            for s in range(10)
        ]
        print(summary(f"{name} (warm {PLAN_WARM_START})", counts), flush=True)


def variant(args: list[str]) -> None:
    """``routes_to_goal`` of one mixture variant (``KEY=VALUE`` items), seeds 0-9."""
    cfg = dict(DEFAULTS)
    for item in args:
        key, value = item.split("=")
        cfg[key] = value if isinstance(cfg[key], str) else type(cfg[key])(value)
    task = make_task("pointmass_obstacles")
    dist = mixture(
        horizon=task.horizon,
        action_dim=task.action_dim,
        num_components=cfg["M"],
        init_std=cfg["std"],
        random_init={"noise": True, "heading": "heading"}[cfg["init"]],
        min_weight=cfg["minw"],
        component_sampling=cfg["cs"],
    )
    planner = sampling_planner(
        distribution=dist,
        transform=make_transform(
            cfg["opt"], elite_fraction=cfg["E"], temperature=cfg["temp"]
        ),
        num_samples=cfg["K"],
        num_iterations=cfg["U"],
        kappa=cfg["kappa"],
        per_component=cfg["cs"] == "stratified",
    )
    plan = eqx.filter_jit(planner.plan)
    components = eqx.filter_jit(planner.components)
    counts = []
    for seed in range(10):
        # The keys of vimpc.experiments.planning.open_loop.
        key_init, key_reset, key_plan, _, key_roll = jax.random.split(
            jax.random.key(seed), 5
        )
        problem = task.problem(task.initial_state(key_reset))
        state = planner.init(key_init)
        for key_warm in jax.random.split(key_plan, cfg["warm"] + 1)[:-1]:
            _, state, _ = plan(key_warm, state, problem)
            if cfg["reset"]:
                d = state.dist
                state = state._replace(
                    dist=d._replace(
                        log_pi=jnp.full_like(d.log_pi, -math.log(cfg["M"])),
                        stds=jnp.full_like(d.stds, cfg["std"]),
                    )
                )
        _, state, _ = plan(key_plan, state, problem)
        means, weights = components(state)
        paths, _ = eqx.filter_jit(problem.rollout)(key_roll, means)
        paths = np.asarray(paths[:, 0])
        labels = routes.route_labels(
            np.asarray(task.positions(paths)), task.route_points()
        )
        reached = np.asarray(eqx.filter_vmap(task.success)(paths))
        weights = np.asarray(weights, np.float64)
        counts.append(routes_to_goal(labels, weights, reached))
        if cfg["verbose"]:
            dist_to_goal = np.linalg.norm(
                paths[:, -1, :2] - np.asarray(task.goal), axis=1
            )
            print(
                seed,
                counts[-1],
                "pi",
                np.round(weights, 2).tolist(),
                labels,
                "dist",
                np.round(dist_to_goal, 2).tolist(),
                flush=True,
            )
    print(json.dumps(cfg), summary("", counts), flush=True)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--cli"]:
        cli(sys.argv[2:])
    else:
        variant(sys.argv[1:])
