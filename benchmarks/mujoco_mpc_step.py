"""One closed-loop MPC step with the MuJoCo oracle: whole-horizon hook vs per-step path.

One command (from the repository root, with the project's environment):

    python benchmarks/mujoco_mpc_step.py                          # svmpc on arm7_reach
    python benchmarks/mujoco_mpc_step.py --task stochastic_halfcheetah --planner svmpc
    python benchmarks/mujoco_mpc_step.py --json

It builds the planner at the task's tuned settings (table 3 for the Lambert tasks),
its controller and the task's oracle model, and times the jitted ``act`` from the
first state, in one process, alternating between the oracle as it is (its planner
rollouts through the whole-horizon hook, one ``mujoco.rollout`` call each) and
``StepOnly(oracle)`` (one call per control step). The first call of each (compile
and warm-start iterations) is reported apart; the medians are of the later calls,
each from the state after that first call. A figure taken while other jobs run is
loaded: the load average is printed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="arm7_reach")
    parser.add_argument("--planner", default="svmpc")
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)

    from vimpc import control
    from vimpc.models.horizon import StepOnly
    from vimpc.planners import build_planner
    from vimpc.tasks import make_task
    from vimpc.tuning import tuned_settings

    task = make_task(args.task)
    planner = build_planner(
        args.planner,
        horizon=task.horizon,
        action_dim=task.action_dim,
        defaults=tuned_settings(task, args.planner),
        overrides={},
    )
    controller = control.make_controller(planner, task)
    key = jax.random.key(0)
    observation = jnp.asarray(task.make_env().reset(key))
    act = eqx.filter_jit(controller.act)
    models = {"hook": task.oracle_model(), "per-step": StepOnly(task.oracle_model())}
    first_s, states = {}, {}
    for name, model in models.items():
        start = time.perf_counter()
        action, states[name], _ = act(key, controller.init(key), observation, model)
        jax.block_until_ready(action)
        first_s[name] = time.perf_counter() - start
    load_before = list(os.getloadavg())
    times: dict[str, list[float]] = {name: [] for name in models}
    for i in range(args.repeats):
        for name, model in models.items():
            start = time.perf_counter()
            action, _, _ = act(jax.random.key(i + 1), states[name], observation, model)
            jax.block_until_ready(action)
            times[name].append(time.perf_counter() - start)
    result = {
        "name": "mujoco_mpc_step",
        "task": args.task,
        "planner": args.planner,
        "repeats": args.repeats,
        "jax_version": jax.__version__,
        "cpu_count": os.cpu_count(),
        "loadavg": load_before,
        "loadavg_after": list(os.getloadavg()),
        "first_call_s": first_s,
    }
    for name, values in times.items():
        result[name] = {
            "median_ms": 1e3 * float(np.median(values)),
            "p90_ms": 1e3 * float(np.quantile(values, 0.9)),
        }
    result["speedup"] = result["per-step"]["median_ms"] / result["hook"]["median_ms"]
    if args.json:
        print(json.dumps(result))
    else:
        print(
            f"{args.task} / {args.planner}: load {load_before[0]:.1f} -> "
            f"{result['loadavg_after'][0]:.1f}"
        )
        for name in models:
            r = result[name]
            print(
                f"  {name:<9} {r['median_ms']:9.1f} ms per MPC step (p90 "
                f"{r['p90_ms']:.1f}; first call {first_s[name]:.1f} s)"
            )
        print(f"  per-step / hook = {result['speedup']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
