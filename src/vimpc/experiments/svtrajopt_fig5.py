"""Reproduction ``svtrajopt-fig5``: fig. 5 of Lambert et al. 2020 (2-D motion planning).

Lambert et al., *Stein Variational Model Predictive Control*, CoRL 2020,
https://arxiv.org/abs/2011.07641, sec. 6.2.

SV-TrajOpt on ``motion_planning_2d`` (the Gaussian-mixture obstacle map) from prior
samples: the particles after 0, 10 and 100 SVGD iterations and after SGD refinement,
the number of distinct routes that the feasible particles take
(:func:`vimpc.routes.feasible_routes`) and whether the best particle is
collision-free. The paper's claim: at least two routes, the best one feasible.
"""

from __future__ import annotations

import pathlib
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from vimpc import progress
from vimpc.experiments._lambert import tuned_planner
from vimpc.io import dumps, write_json
from vimpc.routes import feasible_routes
from vimpc.tasks import make_task


def run_fig5(
    *,
    quick: bool = False,
    out_dir: pathlib.Path | str = "runs/reproduce/svtrajopt-fig5",
    seed: int = 0,
) -> dict[str, Any]:
    """``vimpc reproduce svtrajopt-fig5``: SV-TrajOpt on the Gaussian-mixture map.

    Args:
        quick: the same run (it takes seconds); recorded in the result.
        out_dir: where the figure and ``results.json`` go.
        seed: PRNG seed.

    Returns:
        ``{"rows": [...], "figures": [...]}``.
    """
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    task = make_task("motion_planning_2d")
    problem = task.problem(task.initial_state(None))
    key_init, key_a, key_b = jax.random.split(jax.random.key(seed), 3)
    # 10 SVGD iterations, then 90 more from there: the snapshots at 10 and 100.
    first = tuned_planner(task, "svtrajopt", {"num_iterations": 10})
    rest = tuned_planner(task, "svtrajopt", {"num_iterations": 90})
    rollout = jax.jit(lambda k, c, p: p.rollout(k, c)[0][:, 0])
    state0 = first.init(key_init)
    progress.set_total(100)  # SVGD iterations
    _, state10, _ = jax.jit(first.plan)(key_a, state0, problem)
    progress.advance(10)
    controls, state100, info = jax.jit(rest.plan)(key_b, state10, problem)
    progress.advance(90)
    snapshots = [
        ("t=0 (prior samples)", np.asarray(rollout(key_a, state0.particles, problem))),
        ("t=10", np.asarray(rollout(key_a, state10.particles, problem))),
        ("t=100", np.asarray(rollout(key_a, state100.particles, problem))),
        (
            "refined (50 SGD steps)",
            np.asarray(rollout(key_a, state100.refined, problem)),
        ),
    ]
    refined = snapshots[-1][1]
    best = int(np.argmax(np.asarray(info.log_weights)))
    collide = np.asarray(
        jax.vmap(lambda s: jnp.any(task.in_collision(s)))(jnp.asarray(refined))
    )
    final = np.linalg.norm(refined[:, -1] - np.asarray(task.goal)[None], axis=1)
    routes = feasible_routes(refined, task.route_points(), task.goal, collide)
    figures = []
    try:
        from vimpc.plotting.svmpc import plot_fig5

        path = out_dir / "fig5.png"
        plot_fig5(task, snapshots, best, path)
        figures.append(str(path))
    except ImportError:  # matplotlib is an optional extra
        pass
    row = {
        "label": "svtrajopt",
        "routes": len(routes),
        "route_labels": routes,
        "best_collision_free": bool(not collide[best]),
        "best_final_dist": float(final[best]),
        "best_cost": float(np.asarray(info.costs)[best]),
        "collision_free_particles": int((~collide).sum()),
        "particles": int(refined.shape[0]),
        "paper": {"routes": ">= 2 (fig. 5)", "best_collision_free": True},
    }
    result = {
        "name": "svtrajopt-fig5",
        "quick": quick,
        "rows": [row],
        "figures": figures,
    }
    write_json(out_dir / "results.json", result)
    progress.log(dumps(row))
    return result
