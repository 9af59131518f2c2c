"""Overhead of the native MuJoCo backend through the planner's model contract.

One command (from the repository root, with the project's environment):

    python benchmarks/mujoco_overhead.py            # arm7_reach, 128 rows x H 64
    python benchmarks/mujoco_overhead.py --json     # one JSON object
    python benchmarks/mujoco_overhead.py --task halfcheetah --horizon 30

It times, in one process and on one batch (``--rows`` control sequences of
``--horizon`` steps from the task's start state, ``frame_skip`` physics steps per
control step), the physics steps per second of

* ``direct``: ``mujoco.rollout.rollout`` called directly with NumPy arrays, the
  same thread count and persistent pool as the backend: the floor;
* ``contract``: the jitted ``ModelProblem.rollout`` of the planners with the
  native backend (``MjcfModel``; ``MujocoModel`` for a gymnasium task) and a zero
  cost, i.e. the model contract alone: the whole-horizon hook (the model's
  ``simulate``, one ``jax.pure_callback`` and one ``mujoco.rollout`` call per
  evaluation), the float32 states, the clipping;
* ``contract+cost``: the same with the task's own problem and cost (for the arm
  eq. 94-95 through JAX forward kinematics; for ``stochastic_halfcheetah`` with its
  control noise), which is what a planner pays per evaluation;
* ``per-step`` and ``per-step+cost``: the same two through the per-step path
  (``StepOnly(model)``: one host call and one ``mujoco.rollout`` call per control
  step, H per evaluation), the contract before the hook.

The cases alternate within each repeat, so a changing load hits all of them; the
medians are reported with the ratios to ``direct`` (the issue's target for
``contract / direct``: within 15 %, i.e. a ratio of at least 0.85) and the load
average. A figure taken while other jobs run is loaded: rerun on an idle machine.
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


def _zero_cost(state, action, next_state):
    del action, next_state
    return jnp.zeros((), state.dtype)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="arm7_reach")
    parser.add_argument("--rows", type=int, default=128)
    parser.add_argument("--horizon", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)

    import mujoco
    from mujoco import rollout

    from vimpc.models import mujoco as backend
    from vimpc.models.horizon import StepOnly
    from vimpc.rollout import ModelProblem
    from vimpc.tasks import make_task

    task = make_task(args.task)
    rows, horizon = args.rows, args.horizon
    rng = np.random.default_rng(args.seed)
    controls = rng.uniform(-1, 1, (rows, horizon, task.action_dim)).astype(np.float32)
    state0 = np.asarray(task.initial_state(jax.random.key(0)))
    threads = backend._num_threads()

    # The direct call: the same workspace (threads, MjData, state template) and
    # the same batch, all H x frame_skip physics steps in one call.
    if hasattr(task, "model_path"):  # an MJCF task (arm7_reach)
        frame_skip = task.frame_skip
        model = backend.load_mjcf(task.model_path)
        native = backend.MjcfModel(task.model_path, frame_skip)
        resolved = os.path.realpath(task.model_path)
        datas, template, qpos_at = backend._mjcf_workspace(resolved, threads)
        first = qpos_at  # the state's columns in MuJoCo's state vector
        ctrl = backend.mjcf_controls(model, controls.astype(np.float64))
        warmstart = {"initial_warmstart": np.zeros((rows, model.nv))}
    else:  # a gymnasium locomotion task (halfcheetah, stochastic_halfcheetah, ...)
        env = backend._load(task.env_id)
        frame_skip, model = env.frame_skip, env.model
        backend._widen(model, task.action_scale)
        native = backend.MujocoModel(task.env_id, task.action_scale, task.qpos_drop)
        datas, template, qpos_at = backend._rollout_workspace(task.env_id, threads)
        first = qpos_at + task.qpos_drop  # the dropped root coordinates stay 0
        ctrl = task.action_scale * np.clip(controls.astype(np.float64), -1.0, 1.0)
        warmstart = {}
    initial = np.tile(template, (rows, 1))
    initial[:, qpos_at:first] = 0.0
    initial[:, first : first + state0.size] = state0
    ctrl = np.repeat(ctrl, frame_skip, axis=1)

    def direct():
        out, _ = rollout.rollout(
            model,
            datas[: min(threads, rows)],
            initial,
            ctrl,
            nstep=horizon * frame_skip,
            persistent_pool=True,
            **warmstart,
        )
        return out

    state = jnp.asarray(state0)
    zero = ModelProblem(native, state, _zero_cost, action_dim=task.action_dim)
    full = task.problem(state)
    zero_steps = ModelProblem(
        StepOnly(native), state, _zero_cost, action_dim=task.action_dim
    )
    full_steps = eqx.tree_at(lambda p: p.model, full, StepOnly(full.model))
    key = jax.random.key(args.seed)
    jcontrols = jnp.asarray(controls)
    contract_fn = eqx.filter_jit(lambda p, k, c: p.rollout(k, c)[0])
    cost_fn = eqx.filter_jit(lambda p, k, c: p.rollout(k, c)[1])

    cases = {
        "direct": direct,
        "contract": lambda: jax.block_until_ready(contract_fn(zero, key, jcontrols)),
        "contract+cost": lambda: jax.block_until_ready(cost_fn(full, key, jcontrols)),
        "per-step": lambda: jax.block_until_ready(
            contract_fn(zero_steps, key, jcontrols)
        ),
        "per-step+cost": lambda: jax.block_until_ready(
            cost_fn(full_steps, key, jcontrols)
        ),
    }
    compile_s = {}
    for name, fn in cases.items():  # compile and warm the pool
        start = time.perf_counter()
        fn()
        compile_s[name] = time.perf_counter() - start
    # The states at the end of each control step against the direct call's: the
    # hook's are the direct call's in float32; the per-step path's differ by the
    # float32 rounding between control steps and the solver's warm start, which
    # it zeroes at each control step (printed, not asserted).
    ends = direct()[:, frame_skip - 1 :: frame_skip, first : first + state0.size]
    hooked = np.asarray(contract_fn(zero, key, jcontrols))[:, 0, 1:]
    stepped = np.asarray(contract_fn(zero_steps, key, jcontrols))[:, 0, 1:]
    max_diff = float(np.abs(hooked - ends.astype(np.float32)).max())
    max_diff_steps = float(np.abs(stepped - ends).max())

    load_before = list(os.getloadavg())  # before the timed repeats
    times: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(args.repeats):
        for name, fn in cases.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    steps = rows * horizon * frame_skip
    result = {
        "name": "mujoco_overhead",
        "task": args.task,
        "rows": rows,
        "horizon": horizon,
        "frame_skip": frame_skip,
        "physics_steps_per_call": steps,
        "threads": threads,
        "mujoco_version": mujoco.__version__,
        "jax_version": jax.__version__,
        "cpu_count": os.cpu_count(),
        "loadavg": load_before,
        "repeats": args.repeats,
        "states_max_abs_diff": max_diff,
        "per_step_states_max_abs_diff": max_diff_steps,
        "compile_s": compile_s,
    }
    for name, values in times.items():
        median = float(np.median(values))
        result[name] = {
            "median_s": median,
            "p90_s": float(np.quantile(values, 0.9)),
            "steps_per_s": steps / median,
        }
    for name, label in (
        ("contract", "ratio_contract_to_direct"),
        ("contract+cost", "ratio_contract_cost_to_direct"),
        ("per-step", "ratio_per_step_to_direct"),
        ("per-step+cost", "ratio_per_step_cost_to_direct"),
    ):
        result[label] = result[name]["steps_per_s"] / result["direct"]["steps_per_s"]
    result["loadavg_after"] = list(os.getloadavg())
    if args.json:
        print(json.dumps(result))
    else:
        print(
            f"{args.task}: {rows} rows x H {horizon} x {frame_skip} physics steps, "
            f"{threads} threads, load {result['loadavg'][0]:.1f} -> "
            f"{result['loadavg_after'][0]:.1f}"
        )
        for name in cases:
            r = result[name]
            print(
                f"  {name:<14} {r['steps_per_s']:>12.0f} steps/s  (median "
                f"{1e3 * r['median_s']:.1f} ms, p90 {1e3 * r['p90_s']:.1f} ms)"
            )
        print(
            f"  contract / direct = {result['ratio_contract_to_direct']:.3f}, "
            f"with the cost {result['ratio_contract_cost_to_direct']:.3f}; "
            f"per-step / direct = {result['ratio_per_step_to_direct']:.3f}, "
            f"with the cost {result['ratio_per_step_cost_to_direct']:.3f}"
        )
        print(
            f"  states against the direct call's: contract {max_diff:.1e}, "
            f"per-step {max_diff_steps:.1e}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
