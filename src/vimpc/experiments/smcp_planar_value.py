"""Reproduction ``smcp-planar-value``: SMC planning on ``planar_nav`` with a learned value.

Piché et al. 2019 (https://arxiv.org/abs/1811.00353), sec. 3.3-3.4: SMC-SIR weighs
each particle by ``r / T + V(s_{t+1}) - V(s_t)``; with ``V = 0`` the resampling after
every depth keeps the particles that made the most progress so far, which on
``planar_nav`` (a double integrator that must find a corridor through a 4 x 4 grid
of obstacles, and brake) is greedy and ends in the first obstacles. Here the value
is learned by fitted soft value iteration on the task's own model, over states drawn
from the whole map (:mod:`vimpc.rl.value_iteration`), and SMC-SIR plans with it as
``V(s) = -J(s) / T``, its proposal unchanged (the tuned isotropic Gaussian around
the shifted plan). Rows, over the same closed-loop episodes (keys):

* ``smc-sir-v0``: SMC-SIR with ``V = 0`` and its tuned settings
  (``TUNING["planar_nav"]["smc_sir"]``: 256 particles, horizon 64, T 1);
* ``smc-sir-v0-same-temperature``: the same at the learned-value rows' ``T``;
* ``smc-sir-learned-value``: SMC-SIR with the learned value at ``T``;
* ``smc-sis-learned-value``: SMC-SIS (no resampling) with it.

Rows carry what ``smcp-planar``'s do (``success_rate`` with its Wilson interval,
``crash_rate``, ``mean_cost``, ``final_distance``) and the two-proportion p-value
against ``smc-sir-v0``. The task has ``smcp-planar``'s collision cost of 2000 per
step in an obstacle, for the value and every row. The fitted value is cached in
``<out>/value`` and reused by a later call with the same settings.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time
from typing import Any

import jax
import jax.numpy as jnp

from vimpc import control, progress
from vimpc.experiments.provenance import package_commit
from vimpc.experiments.smcp_planar import evaluate_rows
from vimpc.io import write_json
from vimpc.planners import build_planner
from vimpc.rl import value_iteration as vi
from vimpc.tasks import make_task
from vimpc.tuning import tuned_settings

TASK = "planar_nav"
ROWS = (
    "smc-sir-v0",
    "smc-sir-v0-same-temperature",
    "smc-sir-learned-value",
    "smc-sis-learned-value",
)


@dataclasses.dataclass(frozen=True)
class Budget:
    """Settings of one ``smcp-planar-value`` run.

    Attributes:
        episodes: closed-loop evaluation episodes per row.
        value: the value iteration's settings.
        position_range: states to fit on have positions uniform in
            ``[-position_range, position_range]^2`` (the map is ``[-11, 11]^2``; the
            margin covers a planner that overshoots it).
        max_speed: and velocities uniform in ``[-max_speed, max_speed]^2`` times a
            uniform factor in [0, 1] (more slow states), or zero for a fraction
            ``at_rest``.
        at_rest: see ``max_speed``.
        temperature: the SMC temperature ``T`` of the learned-value rows (the value
            is ``-J / T``); at T = 1 the resampling keeps almost only the best
            particle of each depth, and the value's errors steer it (docs/smcp.md).
        task_overrides: task fields for the value and every row.
    """

    episodes: int
    # The soft minimum at the planners' T: the soft value of the tempered cost that
    # eq. (3.3) asks for.
    value: vi.ValueIterationConfig = vi.ValueIterationConfig(soft_temperature=100.0)
    position_range: float = 15.0
    max_speed: float = 15.0
    at_rest: float = 0.3
    temperature: float = 100.0
    task_overrides: tuple[tuple[str, Any], ...] = (("collision_cost", 2000.0),)

    def value_settings(self) -> dict[str, Any]:
        """What the cached value depends on."""
        return {
            "value": self.value.to_dict(),
            "position_range": self.position_range,
            "max_speed": self.max_speed,
            "at_rest": self.at_rest,
            "task_overrides": dict(self.task_overrides),
        }


FULL = Budget(episodes=20)
QUICK = Budget(episodes=8)


def planar_state_sampler(budget: Budget):
    """``(key, B) -> states[B, 4]`` over the map and its margin (see :class:`Budget`)."""

    def sample(key, num):
        key_pos, key_vel, key_factor, key_rest = jax.random.split(key, 4)
        reach = budget.position_range
        position = jax.random.uniform(key_pos, (num, 2), minval=-reach, maxval=reach)
        speed = budget.max_speed
        velocity = jax.random.uniform(key_vel, (num, 2), minval=-speed, maxval=speed)
        velocity = velocity * jax.random.uniform(key_factor, (num, 1))
        rest = jax.random.bernoulli(key_rest, budget.at_rest, (num, 1))
        return jnp.concatenate([position, jnp.where(rest, 0.0, velocity)], axis=-1)

    return sample


def learned_value(
    budget: Budget, task: Any, out: pathlib.Path, seed: int
) -> tuple[vi.CostToGo, dict[str, Any]]:
    """Fit (or reuse from ``out``) the cost-to-go of ``budget``."""
    settings = {**budget.value_settings(), "seed": seed}
    scale = (10.0, 10.0, 10.0, 10.0)

    def flag_fn(state):
        return task.in_collision(state[:2])

    like = vi.init(
        state_dim=task.state_dim,
        state_scale=scale,
        config=budget.value,
        flag_fn=flag_fn,
        key=jax.random.key(0),
    )
    weights, meta_path = out / "cost_to_go.eqx", out / "value.json"
    if weights.exists() and meta_path.exists():
        meta = json.loads(meta_path.read_text())
        if meta.get("settings") == json.loads(json.dumps(settings)):
            return vi.load(weights, like), meta

    def show(step, loss):
        progress.log(f"value iteration step {step}: loss {loss:.4f}")

    net, history = vi.fit(
        jax.random.key(seed),
        task,
        planar_state_sampler(budget),
        config=budget.value,
        state_scale=scale,
        flag_fn=flag_fn,
        progress_fn=show,
    )
    out.mkdir(parents=True, exist_ok=True)
    vi.save(weights, net)
    meta = {"settings": settings, "history": history, "commit": package_commit()}
    write_json(meta_path, meta)
    return net, meta


def _probe(task: Any, net: vi.CostToGo) -> dict[str, float]:
    # J at rest at a few places: start, goal, an obstacle's centre, the map's centre.
    points = {
        "start": (*task.start, 0.0, 0.0),
        "goal": (*task.goal, 0.0, 0.0),
        "obstacle_-6_-6": (-6.0, -6.0, 0.0, 0.0),
        "centre": (0.0, 0.0, 0.0, 0.0),
    }
    values = vi.grid_values(net, list(points.values()))
    return {name: float(v) for name, v in zip(points, values, strict=True)}


def run(*, quick: bool, out_dir: pathlib.Path, seed: int) -> dict[str, Any]:
    """``vimpc reproduce smcp-planar-value``: rows :data:`ROWS` (module docstring).

    Args:
        quick: :data:`QUICK` (fewer evaluation episodes, the same value).
        out_dir: where the value and ``results.json`` go.
        seed: seed of the value iteration and of the evaluation episodes.

    Returns:
        ``{"rows": [...], "figures": [], "settings": {...}}``.
    """
    budget = QUICK if quick else FULL
    out_dir = pathlib.Path(out_dir)
    task = make_task(TASK, **dict(budget.task_overrides))
    progress.set_total(len(ROWS) + 1)
    start = time.perf_counter()
    net, meta = learned_value(budget, task, out_dir / "value", seed)
    progress.advance()
    tuned = tuned_settings(TASK, "smc_sir")
    horizon = int(tuned.pop("horizon", task.horizon))
    value = vi.smc_value(net, budget.temperature)

    def controller(name, **overrides):
        planner = build_planner(
            name,
            horizon=horizon,
            action_dim=task.action_dim,
            defaults=tuned,
            overrides=overrides,
        )
        return control.make_controller(planner, task)

    same = {"temperature": budget.temperature}
    controllers = {
        "smc-sir-v0": controller("smc_sir"),
        "smc-sir-v0-same-temperature": controller("smc_sir", **same),
        "smc-sir-learned-value": controller("smc_sir", value=value, **same),
        "smc-sis-learned-value": controller("smc_sis", value=value, **same),
    }
    key = jax.random.key(seed + 1)  # the same episodes (keys) for every row
    rows = evaluate_rows(
        key,
        {label: (controllers[label], None) for label in ROWS},
        task,
        budget.episodes,
        compared=ROWS[1:],
    )
    settings = {
        "task": TASK,
        **budget.value_settings(),
        "temperature": budget.temperature,
        "episodes": budget.episodes,
        "smc_sir": {**tuned, "horizon": horizon},
        "value_fit_wall_s": meta["history"]["wall_s"],
        "value_final_loss": meta["history"]["loss"][-1],
        "cost_to_go_at_rest": _probe(task, net),
        "wall_s": time.perf_counter() - start,
    }
    write_json(out_dir / "results.json", {"rows": rows, "settings": settings})
    return {"rows": rows, "figures": [], "settings": settings}
