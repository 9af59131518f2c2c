"""Time a sweep on Ray against running its trials directly (docs/sweep.md, "Measured").

    python benchmarks/sweep_overhead.py [--config sweeps/smoke.yaml] [--out runs/bench_sweep]

1. every trial of the sweep run directly, one after another, as the same ``vimpc``
   command line (``--json --quiet --out DIR``, and ``--no-figures`` and a fresh
   ``JAX_COMPILATION_CACHE_DIR`` as the sweep gives its trials): the wall time of
   each process;
2. ``vimpc sweep CONFIG --max-concurrent 1`` and ``--max-concurrent 2`` (each a fresh
   local Ray): the sweep's wall time, its Ray start-up time, and the trials' own
   process times as the table records them.

The overhead of Ray per trial at one trial at a time is
``(sweep wall - Ray start) / trials - mean direct wall``: submitting the task,
starting (or reusing) a worker, the worker's own ``vimpc`` process being started
from it, and collecting the result into the table. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from vimpc.experiments import sweep  # noqa: E402
from vimpc.experiments.sweep_results import ResultsTable  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--config", default=str(ROOT / "sweeps" / "smoke.yaml"))
    parser.add_argument("--out", default=str(ROOT / "runs" / "bench_sweep"))
    parser.add_argument("--concurrency", default="1,2")
    args = parser.parse_args()
    out = Path(args.out)
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    config = sweep.load_config(args.config)
    trials = sweep.expand(config)
    direct = []
    # As a sweep runs them: no figures, XLA's persistent cache (its own, fresh).
    direct_env = {**env, "JAX_COMPILATION_CACHE_DIR": str(out / "direct_cache")}
    for trial in trials:
        argv = [*trial.argv, "--out", str(out / "direct" / trial.trial_id), "--json", "--quiet"]
        if config.command == "run":
            argv.append("--no-figures")
        begin = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "vimpc.cli", *argv],
            check=True,
            env=direct_env,
            cwd=ROOT,
            capture_output=True,
        )
        direct.append(time.perf_counter() - begin)
    record = {
        "config": args.config,
        "trials": len(trials),
        "load_before": os.getloadavg(),
        "direct_total_s": sum(direct),
        "direct_mean_s": statistics.mean(direct),
        "sweeps": {},
    }
    for n in [int(c) for c in args.concurrency.split(",")]:
        target = out / f"sweep-c{n}"
        begin = time.perf_counter()
        done = subprocess.run(
            [
                sys.executable, "-m", "vimpc.cli", "sweep", args.config, "--out",
                str(target), "--max-concurrent", str(n), "--json", "--quiet",
            ],
            check=True,
            env=env,
            cwd=ROOT,
            capture_output=True,
            text=True,
        )  # fmt: skip
        wall = time.perf_counter() - begin
        payload = json.loads(done.stdout)
        with ResultsTable(target / "results.sqlite") as table:
            inside = [r["wall_s"] for r in table.rows()]
        record["sweeps"][n] = {
            "command_wall_s": wall,
            "sweep_wall_s": payload["wall_s"],
            "ray_start_s": payload["ray_start_s"],
            "trial_process_mean_s": statistics.mean(inside),
            "overhead_per_trial_s": (payload["wall_s"] - payload["ray_start_s"]) * n
            / len(trials)
            - statistics.mean(direct),
            # The same against the trial processes' own times in this sweep.
            "overhead_vs_trial_process_s": (payload["wall_s"] - payload["ray_start_s"])
            * n
            / len(trials)
            - statistics.mean(inside),
            "load_after": os.getloadavg(),
        }
    print(json.dumps(record, indent=2))


if __name__ == "__main__":
    main()
