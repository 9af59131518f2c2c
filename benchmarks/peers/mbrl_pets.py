"""mbrl-lib's PETS planning step (CEM over a probabilistic ensemble); prints one JSON line per case.

Cases (DESIGN.md section 6):
  pets_cem_k500_p20_h30   population K = 500, particles P = 20, horizon 30
  pets_cem_k100_p5_h30    population K = 100, particles P = 5,  horizon 30

Model: mbrl.models.GaussianMLP ensemble of 5 members, 24 -> 200 -> 200 -> 200 -> 200 -> 36
(obs 18 + action 6 in; mean and log-variance of the 18-dim delta out), SiLU, wrapped in
OneDTransitionRewardModel (target is delta, no normaliser, no learned reward) and ModelEnv.
Propagation TS1 = mbrl-lib's ``propagation_method="random_model"`` (each particle row is
sent to a random member at every step; sampled, not mean, predictions). Planner: mbrl-lib's
TrajectoryOptimizerAgent + CEMOptimizer, 5 iterations, elite ratio 0.1, alpha 0.1, actions
in [-1, 1]^6, reward of the next observation r = obs[..., 0] - 0.1 ||a||^2, no termination.
Weights are the library's random initialisation: this is a speed benchmark only.

Timed unit: one ``agent.act(obs)`` = one MPC step (5 CEM iterations over K x P x H rows).
``flop_bound_ms`` is the ideal FP32 lower bound 264e3 FLOP x K x P x H x iterations over the
peak GEMM rate measured here with torch (``peak_gflops``, same thread count).

Run with benchmarks/peers/.venv/bin/python (see setup.sh).
"""

from __future__ import annotations

import argparse
import math
import os

import gymnasium as gym
import mbrl.models
import mbrl.planning
import numpy as np
import omegaconf
import torch
from common import (
    add_cases_argument,
    base_record,
    case_parser,
    emit,
    peak_gflops,
    quantile,
    setup_torch,
    time_calls,
    wait_for_quiet,
)

OBS_DIM = 18
ACT_DIM = 6
ENSEMBLE = 5
HID = 200
NUM_LAYERS = 4  # hidden layers of HID; GaussianMLP adds the 200 -> 2*18 output layer
HORIZON = 30
ITERS = 5
ELITE_RATIO = 0.1
FLOP_PER_ROW_STEP = 264e3  # DESIGN.md section 6
CASES = {
    # name: (population K, particles P, default timed steps)
    "pets_cem_k500_p20_h30": (500, 20, 3),
    "pets_cem_k100_p5_h30": (100, 5, 20),
}
# Any other ``pets_cem_k{K}_p{P}_h{H}`` is run too (benchmarks/peers/scaling.py).
_parse = case_parser(r"pets_cem_k(\d+)_p(\d+)_h(\d+)", "pets_cem_k<K>_p<P>_h<H>")


def parse_case(name: str) -> tuple[int, int, int, int]:
    """``(K, P, H, default timed steps)`` of a case name."""
    k, p, h = _parse(name)
    return k, p, h, CASES.get(name, (k, p, 5))[2]


class _SpacesOnly:
    """ModelEnv reads only observation_space and action_space from the real env."""

    observation_space = gym.spaces.Box(
        -np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float32
    )
    action_space = gym.spaces.Box(-1.0, 1.0, shape=(ACT_DIM,), dtype=np.float32)


def reward_fn(act: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
    return (next_obs[:, 0] - 0.1 * (act**2).sum(-1)).unsqueeze(-1)


def no_termination(act: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
    return torch.zeros(next_obs.shape[0], 1, dtype=torch.bool, device=next_obs.device)


def model_flop_per_row_step(model: mbrl.models.GaussianMLP) -> float:
    """2 x (multiply-adds of one member's linear layers): the FLOP of one row through it."""
    macs = 0
    for layer in list(model.hidden_layers) + [model.mean_and_logvar]:
        lin = layer[0] if isinstance(layer, torch.nn.Sequential) else layer
        macs += lin.in_size * lin.out_size
    return 2.0 * macs


def make_agent(k: int, p: int, propagation: str, seed: int, horizon: int = HORIZON):
    torch.manual_seed(seed)
    ensemble = mbrl.models.GaussianMLP(
        in_size=OBS_DIM + ACT_DIM,
        out_size=OBS_DIM,
        device="cpu",
        num_layers=NUM_LAYERS,
        ensemble_size=ENSEMBLE,
        hid_size=HID,
        deterministic=False,
        propagation_method=propagation,
        activation_fn_cfg={"_target_": "torch.nn.SiLU"},
    )
    dyn = mbrl.models.OneDTransitionRewardModel(
        ensemble, target_is_delta=True, normalize=False, learned_rewards=False
    )
    model_env = mbrl.models.ModelEnv(
        _SpacesOnly(),
        dyn,
        no_termination,
        reward_fn,
        generator=torch.Generator(device="cpu").manual_seed(seed),
    )
    agent_cfg = omegaconf.OmegaConf.create(
        {
            "_target_": "mbrl.planning.TrajectoryOptimizerAgent",
            "_recursive_": False,
            "action_lb": "???",
            "action_ub": "???",
            "planning_horizon": horizon,
            "replan_freq": 1,
            "verbose": False,
            "optimizer_cfg": {
                "_target_": "mbrl.planning.CEMOptimizer",
                "num_iterations": ITERS,
                "elite_ratio": ELITE_RATIO,
                "population_size": k,
                "alpha": 0.1,
                "lower_bound": "???",
                "upper_bound": "???",
                "return_mean_elites": True,
                "clipped_normal": False,
                "device": "cpu",
            },
        }
    )
    agent = mbrl.planning.create_trajectory_optim_agent_for_model(
        model_env, agent_cfg, num_particles=p
    )
    return agent, ensemble


def run_case(
    name: str,
    n_warmup: int,
    n_timed: int,
    threads: int,
    seed: int,
    max_quiet_wait: float,
    propagation: str,
) -> dict:
    k, p, horizon, _ = parse_case(name)
    agent, ensemble = make_agent(k, p, propagation, seed, horizon)
    flop_row = model_flop_per_row_step(ensemble)
    assert flop_row == FLOP_PER_ROW_STEP, flop_row
    rng = np.random.default_rng(seed)
    obs = rng.standard_normal(OBS_DIM).astype(np.float32)

    last_values: list[torch.Tensor] = []

    def callback(population, values, i):
        if i == ITERS - 1:
            last_values[:] = [values.detach().clone()]

    quiet_wait = wait_for_quiet(max_quiet_wait)
    load_start = os.getloadavg()[0]
    actions = []
    with torch.no_grad():
        # the callback only keeps a copy of the last iteration's K values: negligible cost
        times, other_frac = time_calls(
            lambda: actions.append(agent.act(obs, optimizer_callback=callback)),
            n_warmup,
            n_timed,
        )
    action = actions[-1]
    vals = last_values[0]
    elite = vals.topk(int(math.ceil(k * ELITE_RATIO))).values
    med = quantile(times, 0.5)
    flop = FLOP_PER_ROW_STEP * k * p * horizon * ITERS
    rec = base_record(name, "mbrl", "mbrl", threads)
    rec.update(
        {
            "planner": "pets_cem",
            "propagation": "TS1" if propagation == "random_model" else propagation,
            "mbrl_propagation_method": propagation,
            "K": k,
            "P": p,
            "H": horizon,
            "iterations": ITERS,
            "elite_ratio": ELITE_RATIO,
            "ensemble": ENSEMBLE,
            "nx": OBS_DIM,
            "nu": ACT_DIM,
            "dtype": "float32",
            "median_ms": med * 1e3,
            "p90_ms": quantile(times, 0.9) * 1e3,
            "min_ms": min(times) * 1e3,
            "run_s": med,
            "compile_s": 0.0,  # eager PyTorch: nothing compiled
            "times_ms": [t * 1e3 for t in times],
            "n_warmup": n_warmup,
            "n_timed": n_timed,
            # samples = sampled action sequences evaluated per second (K per CEM iteration)
            "samples_per_s": k * ITERS / med,
            "row_steps_per_s": k * p * horizon * ITERS / med,
            "flop_per_row_step": FLOP_PER_ROW_STEP,
            "flop_per_step": flop,
            "achieved_gflops": flop / med / 1e9,
            # quality (random weights, so only a sanity value): mean predicted return of
            # the last CEM iteration's elites, and that the action is finite and in bounds
            "elite_mean_return": float(elite.mean()),
            "action_in_bounds": bool(
                np.all(np.isfinite(action)) and np.all(np.abs(action) <= 1.0)
            ),
        }
    )
    rec["quiet_wait_s"] = quiet_wait
    rec["other_cpu_frac"] = other_frac
    rec["loadavg_1m_start"] = load_start
    rec["loadavg_1m_end"] = os.getloadavg()[0]
    return rec


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_cases_argument(ap, CASES, parse_case, "pets_cem_k<K>_p<P>_h<H>")
    ap.add_argument("--warmup", type=int, default=1)
    ap.add_argument(
        "--timed",
        type=int,
        default=None,
        help="timed steps per case (default: 3 for k500_p20, 20 for k100_p5)",
    )
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--max-quiet-wait",
        type=float,
        default=30.0,
        help="seconds to wait per case for other processes to leave the CPUs idle",
    )
    ap.add_argument(
        "--propagation",
        default="random_model",
        choices=["random_model", "fixed_model", "expectation"],
        help="random_model is TS1 (the DESIGN.md case)",
    )
    ap.add_argument(
        "--peak-reps",
        type=int,
        default=10,
        help="timed 2048x2048 matmuls of each GEMM-peak measurement",
    )
    args = ap.parse_args()
    setup_torch(args.threads)
    for name in args.cases:
        n_timed = args.timed if args.timed is not None else parse_case(name)[3]
        if n_timed < 3:
            ap.error("--timed must be >= 3")
    # The machine may be shared: measure the GEMM peak before and after the cases and keep
    # the best (a peak measured under contention is too low and would inflate the bound).
    wait_for_quiet(args.max_quiet_wait)
    peak_start = peak_gflops(args.threads, reps=args.peak_reps)
    recs = []
    for name in args.cases:
        n_timed = args.timed if args.timed is not None else parse_case(name)[3]
        recs.append(
            run_case(
                name,
                args.warmup,
                n_timed,
                args.threads,
                args.seed,
                args.max_quiet_wait,
                args.propagation,
            )
        )
    wait_for_quiet(args.max_quiet_wait)
    peak_end = peak_gflops(args.threads, reps=args.peak_reps)
    peak = max(peak_start, peak_end)
    for rec in recs:
        flop = rec["flop_per_step"]
        rec["peak_gflops"] = peak
        rec["peak_gflops_start"] = peak_start
        rec["peak_gflops_end"] = peak_end
        rec["peak_method"] = (
            "best of torch.mm 2048x2048 float32, same threads, before+after"
        )
        rec["flop_bound_ms"] = flop / (peak * 1e9) * 1e3
        rec["flop_bound_fraction"] = rec["flop_bound_ms"] / rec["median_ms"]
        emit(rec)


if __name__ == "__main__":
    main()
