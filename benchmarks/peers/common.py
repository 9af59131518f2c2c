"""Helpers shared by the peer benchmark scripts (run inside benchmarks/peers/.venv)."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from importlib import metadata

import torch


def setup_torch(num_threads: int) -> None:
    torch.set_num_threads(num_threads)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:  # already set in this process
        pass


def git_commit() -> str:
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        out = subprocess.run(
            ["git", "-C", here, "rev-parse", "--short", "HEAD"],
            capture_output=True, text=True, check=True, timeout=10,
        )
        return out.stdout.strip()
    except Exception:  # noqa: BLE001 - best effort
        return "unknown"


def version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not-installed"


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def time_calls(fn, n_warmup: int, n_timed: int) -> list[float]:
    """Returns wall-clock seconds of n_timed calls of fn() after n_warmup untimed calls."""
    for _ in range(n_warmup):
        fn()
    times = []
    for _ in range(n_timed):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return times


def quantile(xs: list[float], q: float) -> float:
    """Linear-interpolation quantile (numpy's default), without importing numpy here."""
    s = sorted(xs)
    if len(s) == 1:
        return s[0]
    pos = q * (len(s) - 1)
    lo = int(pos)
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (pos - lo)


def peak_gflops(num_threads: int, n: int = 2048, reps: int = 10) -> float:
    """Best observed FP32 GEMM rate (GFLOP/s) of torch on this CPU with num_threads threads."""
    setup_torch(num_threads)
    a = torch.randn(n, n, dtype=torch.float32)
    b = torch.randn(n, n, dtype=torch.float32)
    c = torch.empty(n, n, dtype=torch.float32)
    for _ in range(3):
        torch.mm(a, b, out=c)
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        torch.mm(a, b, out=c)
        best = min(best, time.perf_counter() - t0)
    return 2.0 * n**3 / best / 1e9


def emit(record: dict) -> None:
    print(json.dumps(record), flush=True)


def base_record(name: str, peer: str, peer_dist: str, num_threads: int) -> dict:
    return {
        "name": name,
        "peer": peer,
        "peer_version": version(peer_dist),
        "torch_version": torch.__version__,
        "python_version": sys.version.split()[0],
        "device": "cpu",
        "cpu": cpu_name(),
        "num_threads": num_threads,
        "git_commit": git_commit(),
    }
