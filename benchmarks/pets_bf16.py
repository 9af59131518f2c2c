"""Planning with bfloat16 ensemble matmuls against float32, on a trained PETS run.

    PYTHONPATH=src python benchmarks/pets_bf16.py RUN_DIR [--episodes 5] [--json]

``RUN_DIR`` is a trained MBRL run (``vimpc train`` or a run of ``vimpc reproduce
pets-cartpole``). Its learned ensemble plans closed-loop episodes in the true
environment twice per seed, once with float32 matmuls and once with bfloat16 ones
(``ProbabilisticEnsemble.with_matmul_dtype``; float32 accumulation), with the same
keys. Prints each dtype's mean and standard deviation of the episode return, the
paired differences, Welch's t-test, and the median time per MPC step. The figures
are in docs/speed.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics

import jax
import numpy as np

from vimpc import stats
from vimpc.rl import saved_run


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.episodes < 2:
        ap.error(f"--episodes must be >= 2 for a t-test, got {args.episodes}")
    run = saved_run.load(args.run_dir)
    if not isinstance(run, saved_run.LoadedRun):
        ap.error(f"{args.run_dir!r} is a SAC run, not a model-based one")
    runs = {
        dtype: dataclasses.replace(run, model=run.model.with_matmul_dtype(dtype))
        for dtype in ("float32", "bfloat16")
    }
    load_before = os.getloadavg()[0]
    returns: dict[str, list[float]] = {d: [] for d in runs}
    step_ms: dict[str, list[float]] = {d: [] for d in runs}
    for episode in range(args.episodes):
        key = jax.random.key(args.seed + episode)
        for dtype, loaded in runs.items():
            ep = loaded.run_episode(key)
            returns[dtype].append(float(ep.total_return))
            step_ms[dtype] += [float(t) for t in np.asarray(ep.ms_per_step)[1:]]
    diffs = [b - a for a, b in zip(returns["float32"], returns["bfloat16"], strict=True)]
    out = {
        "run_dir": args.run_dir,
        "task": run.task.name,
        "planner": run.config.planner,
        "episodes": args.episodes,
        "returns": returns,
        "mean_return": {d: statistics.fmean(r) for d, r in returns.items()},
        "std_return": {d: statistics.stdev(r) for d, r in returns.items()},
        "mean_paired_difference": statistics.fmean(diffs),
        "welch_p": stats.welch_test(returns["bfloat16"], returns["float32"])["p_value"],
        "ms_per_step_median": {d: statistics.median(t) for d, t in step_ms.items()},
        "load_1m": [load_before, os.getloadavg()[0]],
    }
    if args.json:
        print(json.dumps(out))
    else:
        for dtype in runs:
            print(
                f"{dtype:9s} return {out['mean_return'][dtype]:9.2f} "
                f"± {out['std_return'][dtype]:7.2f}  "
                f"{out['ms_per_step_median'][dtype]:7.1f} ms/step"
            )
        print(
            f"bfloat16 - float32 (paired): {out['mean_paired_difference']:+.2f}; "
            f"Welch p = {out['welch_p']:.3g}; load {out['load_1m']}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
