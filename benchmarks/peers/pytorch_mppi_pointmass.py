"""pytorch_mppi's MPPI on the DESIGN.md section 6 point-mass cases; prints one JSON line per case.

Cases (DESIGN.md section 6):
  mppi_pointmass_k1000_h30   K = 1000, H = 30
  mppi_pointmass_k4096_h64   K = 4096, H = 64

Problem: double integrator x = (p, v) in R^4, u in [-2, 2]^2, dt = 0.05,
p' = p + dt v + 0.5 dt^2 u, v' = v + dt u; running cost ||p - g||^2 + 0.1 ||v||^2 + 0.01 ||u||^2,
g = (1, 1), start x = 0, no terminal cost; noise sigma = 1 per axis, lambda = 1, float32, CPU.

Timed unit: one ``mppi.command(state)`` (pytorch_mppi shifts the nominal sequence, then
plans once). Quality metric: distance to the goal after a 100-step closed loop on the true
dynamics with a fresh controller.

Run with benchmarks/peers/.venv/bin/python (see setup.sh).
"""

from __future__ import annotations

import argparse
import math
import os
import time

import torch
from common import (
    add_cases_argument,
    base_record,
    case_parser,
    emit,
    quantile,
    setup_torch,
    time_calls,
    wait_for_quiet,
)
from pytorch_mppi import MPPI

DT = 0.05
U_MAX = 2.0
GOAL = (1.0, 1.0)
CASES = {
    "mppi_pointmass_k1000_h30": (1000, 30),
    "mppi_pointmass_k4096_h64": (4096, 64),
}
# Any other ``mppi_pointmass_k{K}_h{H}`` is run too (benchmarks/peers/scaling.py).
parse_case = case_parser(r"mppi_pointmass_k(\d+)_h(\d+)", "mppi_pointmass_k<K>_h<H>")


DTYPE = torch.float32


def dynamics(x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    p, v = x[..., :2], x[..., 2:]
    p_next = p + DT * v + (0.5 * DT * DT) * u
    v_next = v + DT * u
    return torch.cat([p_next, v_next], dim=-1)


_GOAL = torch.tensor(GOAL, dtype=DTYPE)


def running_cost(x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    p, v = x[..., :2], x[..., 2:]
    return ((p - _GOAL) ** 2).sum(-1) + 0.1 * (v**2).sum(-1) + 0.01 * (u**2).sum(-1)


def make_mppi(k: int, h: int, mode: str = "eager") -> MPPI:
    # mode "compile": the dynamics and the running cost through torch.compile
    # (inductor); pytorch_mppi's own loop over the horizon stays Python.
    dyn, cost = dynamics, running_cost
    if mode == "compile":
        dyn = torch.compile(dynamics, fullgraph=True, dynamic=False)
        cost = torch.compile(running_cost, fullgraph=True, dynamic=False)
    return MPPI(
        dyn,
        cost,
        nx=4,
        noise_sigma=torch.eye(2, dtype=DTYPE),  # sigma = 1 per axis (covariance I)
        num_samples=k,
        horizon=h,
        device="cpu",
        lambda_=1.0,
        u_min=torch.full((2,), -U_MAX, dtype=DTYPE),
        u_max=torch.full((2,), U_MAX, dtype=DTYPE),
        terminal_state_cost=None,
    )


def closed_loop(k: int, h: int, steps: int, seed: int, mode: str = "eager") -> dict:
    torch.manual_seed(seed)
    mppi = make_mppi(k, h, mode)
    x = torch.zeros(4, dtype=DTYPE)
    total_cost = 0.0
    t0 = time.perf_counter()
    for _ in range(steps):
        u = mppi.command(x).clamp(-U_MAX, U_MAX)
        x = dynamics(x, u)
        total_cost += float(running_cost(x, u))
    wall = time.perf_counter() - t0
    final_dist = float(torch.linalg.norm(x[:2] - _GOAL))
    return {
        "final_dist": final_dist,
        "closed_loop_steps": steps,
        "avg_cost_per_step": total_cost / steps,
        "real_time_factor": steps * DT / wall,
    }


def run_case(
    name: str,
    n_warmup: int,
    n_timed: int,
    threads: int,
    seed: int,
    max_quiet_wait: float,
    mode: str = "eager",
    quality_steps: int = 100,
) -> dict:
    k, h = parse_case(name)
    torch.manual_seed(seed)
    mppi = make_mppi(k, h, mode)
    x0 = torch.zeros(4, dtype=DTYPE)
    quiet_wait = wait_for_quiet(max_quiet_wait)
    load_start = os.getloadavg()[0]
    with torch.no_grad():
        # The first call compiles in mode "compile": timed apart, never counted.
        start = time.perf_counter()
        mppi.command(x0)
        first_call_s = time.perf_counter() - start
        times, other_frac = time_calls(
            lambda: mppi.command(x0), max(n_warmup - 1, 0), n_timed
        )
        quality = (
            closed_loop(k, h, steps=quality_steps, seed=seed, mode=mode)
            if quality_steps
            else {"final_dist": None, "closed_loop_steps": 0}
        )
    med = quantile(times, 0.5)
    rec = base_record(name, "pytorch_mppi", "pytorch-mppi", threads)
    rec.update(
        {
            "planner": "mppi",
            "mode": mode,
            "K": k,
            "H": h,
            "nx": 4,
            "nu": 2,
            "dtype": "float32",
            "median_ms": med * 1e3,
            "p90_ms": quantile(times, 0.9) * 1e3,
            "min_ms": min(times) * 1e3,
            "run_s": med,
            # eager: nothing compiled; compile: the first call (compile + one run)
            "compile_s": first_call_s if mode == "compile" else 0.0,
            "first_call_s": first_call_s,
            "times_ms": [t * 1e3 for t in times],
            "n_warmup": n_warmup,
            "n_timed": n_timed,
            # samples = sampled control sequences (rollouts) per second
            "samples_per_s": k / med,
            "rollout_steps_per_s": k * h / med,
        }
    )
    rec.update(quality)
    rec["quiet_wait_s"] = quiet_wait
    rec["other_cpu_frac"] = other_frac
    rec["loadavg_1m_start"] = load_start
    rec["loadavg_1m_end"] = os.getloadavg()[0]
    assert not quality_steps or math.isfinite(rec["final_dist"])
    return rec


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_cases_argument(ap, CASES, parse_case, "mppi_pointmass_k<K>_h<H>")
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--timed", type=int, default=50)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--max-quiet-wait",
        type=float,
        default=30.0,
        help="seconds to wait per case for other processes to leave the CPUs idle",
    )
    ap.add_argument(
        "--mode",
        default="eager",
        choices=["eager", "compile"],
        help="compile: dynamics and cost through torch.compile (inductor)",
    )
    ap.add_argument(
        "--skip-quality",
        action="store_true",
        help="no 100-step closed loop after timing (final_dist is then null)",
    )
    args = ap.parse_args()
    if args.timed < 20:
        ap.error("--timed must be >= 20")
    setup_torch(args.threads)
    for name in args.cases:
        emit(
            run_case(
                name,
                args.warmup,
                args.timed,
                args.threads,
                args.seed,
                args.max_quiet_wait,
                args.mode,
                0 if args.skip_quality else 100,
            )
        )


if __name__ == "__main__":
    main()
