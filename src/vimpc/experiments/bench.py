"""Speed suites of ``vimpc bench`` (DESIGN.md section 6).

Each case builds a planner and a problem, compiles one MPC step (plan + shift) with
``jax.jit(...).lower(...).compile()`` (timed apart), runs it a few times to warm up,
then times at least ``repeats`` calls with ``time.perf_counter`` and
``jax.block_until_ready``. Results are one JSON object per case with the fields of
DESIGN.md section 6 (``name, median_ms, p90_ms, compile_s, samples_per_s, device,
jax_version``, plus ``flop_bound_ms`` for ensemble cases).

Cases register in ``CASES`` as ``name -> "module:function"``; the function takes
``repeats`` and returns a :class:`Case` ready to time.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import numpy as np

from vimpc import noise
from vimpc.experiments.provenance import installed_version, package_commit


class Case(NamedTuple):
    """A benchmark case ready to time.

    Attributes:
        step_fn: a pure function ``(key, carry) -> carry`` for one MPC step; jitted here.
        carry: its initial carry (planner state, problem, ...).
        samples: rollouts per step (N * P), for ``samples_per_s``.
        extra: fields added to the JSON (settings, ``flop_bound_ms``, quality metric).
        quality_fn: optional ``(carry) -> dict`` computed after timing.
    """

    step_fn: Callable[[Any, Any], Any]
    carry: Any
    samples: int
    extra: dict[str, Any]
    quality_fn: Callable[[Any], dict[str, Any]] | None = None


CASES: dict[str, str] = {
    "pets_cem_k500_p20_h30": "vimpc.experiments.bench_pets:pets_cem_k500_p20_h30",
    "pets_cem_k100_p5_h30": "vimpc.experiments.bench_pets:pets_cem_k100_p5_h30",
    "paets_k500_p20_h30": "vimpc.experiments.bench_pets:paets_k500_p20_h30",
    "pets_cem_k100_p5_h30_bf16": "vimpc.experiments.bench_pets:pets_cem_k100_p5_h30_bf16",
    "pets_cem_k500_p20_h30_bf16": "vimpc.experiments.bench_pets:pets_cem_k500_p20_h30_bf16",
    "mppi_pointmass_k1000_h30": "vimpc.experiments.bench_cases:mppi_pointmass_k1000_h30",
    "mppi_pointmass_k4096_h64": "vimpc.experiments.bench_cases:mppi_pointmass_k4096_h64",
    "svmpc_planar_nav": "vimpc.experiments.bench_svmpc:svmpc_planar_nav",
    "svmpc_planar_nav_peer_setting": "vimpc.experiments.bench_svmpc:svmpc_planar_nav_peer_setting",
    "smc_sir_pointmass_wall": "vimpc.experiments.bench_smc:smc_sir_pointmass_wall",
}


def git_commit() -> str | None:
    """The short commit of the running vimpc's source, or None where it is unknown.

    See :func:`vimpc.experiments.provenance.package_commit` (the checkout that holds
    the package, not the working directory).
    """
    return package_commit()


def run_case(name: str, *, repeats: int = 20, seed: int = 0) -> dict[str, Any]:
    """Time one case and return its JSON record.

    Args:
        name: a key of ``CASES``.
        repeats: timed calls after warm-up (at least 5).
        seed: PRNG seed.

    Returns:
        The record.
    """
    if name not in CASES:
        raise KeyError(
            f"unknown bench case {name!r}; valid: {', '.join(sorted(CASES))}"
        )
    module, func = CASES[name].split(":")
    case: Case = getattr(importlib.import_module(module), func)(repeats=repeats)
    return {"name": name, **time_case(case, repeats=repeats, seed=seed)}


def time_case(case: Case, *, repeats: int = 20, seed: int = 0) -> dict[str, Any]:
    """Compile and time one :class:`Case`: its record, without the name."""
    step = jax.jit(case.step_fn)
    key = jax.random.key(seed)
    start = time.perf_counter()
    compiled = step.lower(key, case.carry).compile()
    compile_s = time.perf_counter() - start
    carry = case.carry
    keys = jax.random.split(key, repeats + 2)
    for k in keys[:2]:  # warm-up, never counted
        carry = jax.block_until_ready(compiled(k, carry))
    times = []
    for k in keys[2:]:
        start = time.perf_counter()
        carry = jax.block_until_ready(compiled(k, carry))
        times.append((time.perf_counter() - start) * 1e3)
    times = np.asarray(times)
    median = float(np.median(times))
    record = {
        "median_ms": median,
        "p90_ms": float(np.percentile(times, 90)),
        "times_ms": [float(t) for t in times],
        "compile_s": compile_s,
        "samples_per_s": case.samples / (median / 1e3),
        "repeats": int(repeats),
        "device": jax.devices()[0].device_kind,
        "platform": jax.devices()[0].platform,
        "jax_version": jax.__version__,
        "noise_generator": noise.default_generator(),
        "commit": git_commit(),
        "version": installed_version(),
        **case.extra,
    }
    if case.quality_fn is not None:
        record.update(case.quality_fn(carry))
    return record
