"""Reproduction ``smcp-toy``: fig. 4.1 of Piché et al. 2019 (SIR, SIS, CEM on the wall).

Piché, Thomas, Ibrahim, Bengio & Pal, *Probabilistic Planning with Sequential Monte
Carlo Methods*, ICLR 2019, https://arxiv.org/abs/1811.00353, sec. 4.1.

One open-loop plan from the start of ``pointmass_wall`` with each of SMCP-SIR,
SMCP-SIS (isotropic Gaussian proposal around 0, ``V = 0``) and CEM (Gaussian
initialised with the same isotropic spread, updated for ``CEM_ITERATIONS`` iterations,
the paper's "until convergence": 50 updates), 1500 particles each. For every plan the
share of the planned mass that passes above and below the wall is measured: a path
passes the wall when it ends beyond the wall's abscissa, and its side is its route
class around the wall's centre (:mod:`vimpc.routes`, ``"L"`` = above), the same
classes that ``vimpc plan`` counts as ``mode_mass``. Paths that end before the wall
count for neither side, so ``mass_above + mass_below <= 1``.

The paper gives no numbers, only the figure: SIR keeps both routes, SIS explores
poorly, CEM finds one route and forgets the other. The paper gives neither the
horizon nor the temperature nor the proposal's spread nor the resampling scheme; the
values below are ours, and the result depends on them (measured for issue 5, route
masses over 10 seeds each):

* With V = 0, SIR is greedy: every resampling copies the particles that have made the
  most progress so far, so the genealogy of the final particles coalesces onto the
  front-runners within a few depths (a travelling-wave effect), and a strong selection
  (a low temperature) leaves them all on one side: T = 0.1, H = 50 (multinomial, no
  absorbing goal) kept both routes in 0/10 seeds; at H = 120, T = 0.3 in 1/10
  (multinomial, seeds 0-9) and 4/10 (systematic, seeds 10-19).
* A weak selection (T = 0.35) makes slow progress, so it needs a long horizon to get
  past the wall: H = 120 gets 92 % of the mass past it.
* Systematic resampling adds less noise to the genealogy than multinomial: at
  T = 0.35, H = 120 both routes are kept in 9/10, 8/10 and 9/10 seeds (seeds 0-9,
  10-19, 20-29) against 5/10 with multinomial.
* The goal absorbs (``PointmassWall.goal_tolerance``): without it the reward, 0/0 at
  the goal, makes the particles hovering nearest to it dominate after arrival and the
  genealogy collapses there (1/10 seeds instead of 5/10, multinomial).
"""

from __future__ import annotations

import pathlib
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from vimpc import progress, routes
from vimpc.planners.presets import cem
from vimpc.planners.proposals import GaussianProposal, ZeroValue
from vimpc.planners.smc import normalized_ess, smc_particles
from vimpc.tasks import make_task

NUM_SAMPLES = 1500  # sec. 4.1
HORIZON = 120
TEMPERATURE = 0.35
NOISE_STD = 1.0
RESAMPLING = "systematic"
CEM_ITERATIONS = 50  # fig. 4.1 (c): "we needed to update the parameters 50 times"
SEEDS_FULL = 10
SEEDS_QUICK = 3
BOTH_ROUTES = 0.2  # each side carries at least this share (issue 5)
ONE_SIDE = 0.95
FIGURE_SEEDS = 2  # rows of the figure


def side_masses(task, states: np.ndarray, weights: np.ndarray) -> dict[str, float]:
    """Shares of the weighted paths that pass above and below the wall.

    Args:
        task: the :class:`~vimpc.tasks.pointmass.PointmassWall` task.
        states: ``[S, T + 1, nx]`` paths.
        weights: ``[S]`` non-negative weights.

    Returns:
        ``{"mass_above", "mass_below", "mass_past", "mode_mass_above"}``;
        ``mass_past`` is the share of paths that end beyond the wall (``mass_above +
        mass_below``), ``mode_mass_above`` the share of route class "above" whether
        or not the path gets past the wall (the ``mode_mass`` of ``vimpc plan``).
    """
    positions = np.asarray(task.positions(np.asarray(states)), np.float64)
    weights = np.asarray(weights, np.float64)
    total = weights.sum()
    weights = (
        np.full(weights.shape, 1.0 / weights.size) if total <= 0 else weights / total
    )
    labels = np.asarray(routes.route_labels(positions, task.route_points()))
    past = positions[:, -1, 0] > task.wall_x
    above = float(np.sum(weights * (past & (labels == "L"))))
    below = float(np.sum(weights * (past & (labels == "R"))))
    return {
        "mass_above": above,
        "mass_below": below,
        "mass_past": above + below,
        # Route classes alone, past the wall or not: what `vimpc plan` counts.
        "mode_mass_above": float(np.sum(weights * (labels == "L"))),
    }


def _smc_plan(task, *, resampling, num_samples, horizon, temperature, noise_std):
    problem = task.problem(task.initial_state(jax.random.key(0)))
    sweep = eqx.filter_jit(
        lambda k: smc_particles(
            k,
            problem,
            proposal=GaussianProposal(noise_std),
            value=ZeroValue(),
            nominal=jnp.zeros((horizon, task.action_dim), jnp.float32),
            num_samples=num_samples,
            temperature=temperature,
            resampling=resampling,
        )
    )
    return sweep


def _cem_plan(task, *, num_samples, horizon, noise_std, iterations):
    planner = cem(
        horizon=horizon,
        action_dim=task.action_dim,
        num_samples=num_samples,
        num_iterations=iterations,
        init_std=noise_std,
    )
    problem = task.problem(task.initial_state(jax.random.key(0)))

    def run(key):
        key_init, key_plan, key_post, key_roll = jax.random.split(key, 4)
        state = planner.init(key_init)
        _, state, info = planner.plan(key_plan, state, problem)
        controls, log_w = planner.posterior(key_post, state, num_samples)
        states, _ = problem.rollout(key_roll, controls)
        return states[:, 0], log_w, info.ess, state.dist.std.mean()

    return eqx.filter_jit(run)


def toy(
    *,
    seeds: int = SEEDS_FULL,
    seed: int = 0,
    num_samples: int = NUM_SAMPLES,
    horizon: int = HORIZON,
    temperature: float = TEMPERATURE,
    noise_std: float = NOISE_STD,
    cem_iterations: int = CEM_ITERATIONS,
    resampling: str = RESAMPLING,
) -> dict[str, Any]:
    """Plan once per seed with SIR, SIS and CEM and measure the route masses.

    Args:
        seeds: independent plans per method.
        seed: base seed; plan ``i`` uses ``seed + i``.
        num_samples: N for every method.
        horizon: H.
        temperature: SMC's reward temperature.
        noise_std: spread of the isotropic proposal and of CEM's initial Gaussian.
        cem_iterations: CEM updates.
        resampling: SIR's resampling scheme, ``"systematic"`` or ``"multinomial"``.

    Returns:
        ``{"task", "per_seed": {label: [dict per seed]}, "paths": {label: [(states,
        weights), ...]}}`` with the paths of the first ``FIGURE_SEEDS`` seeds.
    """
    task = make_task("pointmass_wall")
    settings = dict(num_samples=num_samples, horizon=horizon, noise_std=noise_std)
    sweeps = {
        "smc-sir": _smc_plan(
            task, resampling=resampling, temperature=temperature, **settings
        ),
        "smc-sis": _smc_plan(
            task, resampling=None, temperature=temperature, **settings
        ),
    }
    cem_run = _cem_plan(task, iterations=cem_iterations, **settings)
    per_seed: dict[str, list[dict[str, float]]] = {
        "smc-sir": [],
        "smc-sis": [],
        "cem": [],
    }
    paths: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    progress.set_total(seeds)
    for i in range(seeds):
        key = jax.random.key(seed + i)
        for label, sweep in sweeps.items():
            parts = sweep(key)
            weights = np.exp(np.asarray(parts.log_weights, np.float64))
            record = side_masses(task, np.asarray(parts.states), weights)
            record["ess"] = float(parts.ess_per_depth[-1])
            record["normalized_ess"] = float(
                normalized_ess(parts.ess_per_depth, num_samples)
            )
            per_seed[label].append(record)
            if i < FIGURE_SEEDS:
                paths.setdefault(label, []).append((np.asarray(parts.states), weights))
        states, log_w, ess, std = cem_run(key)
        weights = np.exp(np.asarray(log_w, np.float64))
        record = side_masses(task, np.asarray(states), weights)
        record["ess"] = float(ess)  # elites of the last update
        record["final_std"] = float(std)
        per_seed["cem"].append(record)
        if i < FIGURE_SEEDS:
            paths.setdefault("cem", []).append((np.asarray(states), weights))
        progress.advance()
    return {"task": task, "per_seed": per_seed, "paths": paths}


def summarize(per_seed: list[dict[str, float]]) -> dict[str, Any]:
    """Mean masses and ESS over seeds and the seed counts the issue's targets use."""
    above = np.array([r["mass_above"] for r in per_seed])
    below = np.array([r["mass_below"] for r in per_seed])
    out: dict[str, Any] = {
        "mass_above": float(above.mean()),
        "mass_below": float(below.mean()),
        "mass_past": float((above + below).mean()),
        "mode_mass_above_per_seed": [
            round(float(r.get("mode_mass_above", np.nan)), 3) for r in per_seed
        ],
        "ess": float(np.mean([r["ess"] for r in per_seed])),
        "seeds": len(per_seed),
        "seeds_both_routes": int(
            np.sum((above >= BOTH_ROUTES) & (below >= BOTH_ROUTES))
        ),
        "seeds_one_side_95": int(np.sum(np.maximum(above, below) >= ONE_SIDE)),
        # Sides with at least 20 % of one plan's mass, median over seeds.
        "routes": float(
            np.median((above >= BOTH_ROUTES).astype(int) + (below >= BOTH_ROUTES))
        ),
        "mass_above_per_seed": [round(float(a), 3) for a in above],
        "mass_below_per_seed": [round(float(b), 3) for b in below],
    }
    if "normalized_ess" in per_seed[0]:
        out["normalized_ess"] = float(np.mean([r["normalized_ess"] for r in per_seed]))
    if "final_std" in per_seed[0]:
        out["final_std"] = float(np.mean([r["final_std"] for r in per_seed]))
    return out


PAPER = {
    # Fig. 4.1 is qualitative: SIR keeps both routes, CEM one, SIS explores poorly.
    "smc-sir": {"routes": 2},
    "smc-sis": {"routes": "few particles reach past the wall"},
    "cem": {"routes": 1, "iterations": CEM_ITERATIONS},
}


def run(*, quick: bool, out_dir: pathlib.Path, seed: int) -> dict[str, Any]:
    """``vimpc reproduce smcp-toy``: rows ``smc-sir``, ``smc-sis``, ``cem``; a figure.

    Args:
        quick: 3 seeds instead of 10 (same particles and horizon).
        out_dir: where the figure goes.
        seed: base seed.

    Returns:
        ``{"rows": [...], "figures": [path]}``.
    """
    from vimpc.plotting.smc import draw_toy  # matplotlib only when drawing

    result = toy(seeds=SEEDS_QUICK if quick else SEEDS_FULL, seed=seed)
    rows = []
    for label in ("smc-sir", "smc-sis", "cem"):
        rows.append(
            {
                "label": label,
                **summarize(result["per_seed"][label]),
                "paper": PAPER[label],
            }
        )
    out_dir = pathlib.Path(out_dir)
    notes = {
        label: [
            f"seed {seed + i}: above {r['mass_above']:.2f}, below {r['mass_below']:.2f}"
            for i, r in enumerate(result["per_seed"][label][:FIGURE_SEEDS])
        ]
        for label in result["paths"]
    }
    figure = draw_toy(
        result["task"], result["paths"], out_dir / "smcp_toy.png", notes=notes
    )
    return {
        "rows": rows,
        "figures": [str(figure)],
        "settings": {
            "num_samples": NUM_SAMPLES,
            "horizon": HORIZON,
            "temperature": TEMPERATURE,
            "noise_std": NOISE_STD,
            "cem_iterations": CEM_ITERATIONS,
            "resampling": RESAMPLING,
            "goal_tolerance": result["task"].goal_tolerance,
            "proposal": "isotropic Gaussian (truncated to [-1, 1]), V = 0",
        },
    }
