"""Threefry against Philox base noise, in one process (docs/speed.md).

Times (1) drawing the base noise of an MPPI step alone, for the shapes of the
``mppi_pointmass_*`` bench cases, and (2) whole ``vimpc bench`` cases traced under
each generator, alternating the two so that load from other jobs falls on both.
Prints one JSON object per measurement and the 1-minute load average beside it.

    PYTHONPATH=src python benchmarks/noise_speed.py [--cases mppi_pointmass_k1000_h30 ...]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import numpy as np

from vimpc import noise
from vimpc.experiments import bench


def time_fn(fn, *args, repeats: int) -> float:
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
    return float(np.median(times)) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--cases",
        nargs="*",
        default=["mppi_pointmass_k1000_h30", "mppi_pointmass_k4096_h64"],
    )
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    for shape in ((1000, 30, 2), (4096, 64, 2), (10000, 18)):
        for rnd in range(args.rounds):
            for gen in noise.GENERATORS:
                fn = jax.jit(lambda k, g=gen, s=shape: noise.normal(k, s, generator=g))
                ms = time_fn(fn, jax.random.key(rnd), repeats=args.repeats)
                print(
                    json.dumps(
                        {
                            "what": "normal",
                            "shape": shape,
                            "generator": gen,
                            "round": rnd,
                            "median_ms": ms,
                            "load_1m": os.getloadavg()[0],
                        }
                    ),
                    flush=True,
                )
    for case in args.cases:
        for rnd in range(args.rounds):
            for gen in noise.GENERATORS:
                with noise.use_generator(gen):
                    rec = bench.run_case(case, repeats=args.repeats)
                print(
                    json.dumps(
                        {
                            "what": "bench",
                            "case": case,
                            "generator": gen,
                            "round": rnd,
                            "median_ms": rec["median_ms"],
                            "compile_s": rec["compile_s"],
                            "quality": {k: rec[k] for k in ("final_dist",) if k in rec},
                            "load_1m": os.getloadavg()[0],
                        }
                    ),
                    flush=True,
                )


if __name__ == "__main__":
    main()
