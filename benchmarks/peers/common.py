"""Helpers shared by the peer benchmark scripts (run inside benchmarks/peers/.venv)."""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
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
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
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


def _cpu_jiffies() -> tuple[int, int]:
    """(busy, total) jiffies of the whole machine from /proc/stat."""
    with open("/proc/stat") as f:
        vals = [int(v) for v in f.readline().split()[1:]]
    idle = vals[3] + vals[4]  # idle + iowait
    total = sum(vals[:8])  # guest time is already counted in user
    return total - idle, total


def _own_cpu_s() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


class OtherLoad:
    """Measures the CPU share that *other* processes took while the block ran.

    other_cpu_frac = (machine busy time - this process's CPU time) / (cores x wall time).
    Near 0 means the timing was not disturbed; the project machines are shared by several
    sessions, so every record carries it.
    """

    def __enter__(self):
        self._busy0, self._tot0 = _cpu_jiffies()
        self._own0 = _own_cpu_s()
        return self

    def __exit__(self, *exc):
        busy1, tot1 = _cpu_jiffies()
        own = _own_cpu_s() - self._own0
        hz = os.sysconf("SC_CLK_TCK")
        busy = (busy1 - self._busy0) / hz
        total = (tot1 - self._tot0) / hz
        self.frac = max(0.0, busy - own) / total if total > 0 else 0.0
        return False


def wait_for_quiet(
    max_wait_s: float, threshold: float = 0.1, window_s: float = 1.0
) -> float:
    """Waits (up to max_wait_s) until other processes use < threshold of the CPUs for one window.

    Returns the seconds waited. Best effort only: it cannot stop others from starting later.
    """
    t0 = time.perf_counter()
    while True:
        with OtherLoad() as load:
            time.sleep(window_s)
        if load.frac < threshold or time.perf_counter() - t0 >= max_wait_s:
            return time.perf_counter() - t0


def _autogroup() -> str:
    """The scheduler autogroup line of this process, e.g. '/autogroup-7 nice -20'."""
    try:
        with open("/proc/self/autogroup") as f:
            return f.read().strip()
    except OSError:
        return "n/a"


def time_calls(fn, n_warmup: int, n_timed: int) -> tuple[list[float], float]:
    """Wall-clock seconds of n_timed calls of fn() after n_warmup untimed calls.

    Returns (times, other_cpu_frac during the timed calls).
    """
    for _ in range(n_warmup):
        fn()
    times = []
    with OtherLoad() as load:
        for _ in range(n_timed):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
    return times, load.frac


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
        "nice": os.nice(0),
        "autogroup": _autogroup(),
        "git_commit": git_commit(),
    }


def case_parser(pattern: str, form: str):
    """A parser of case names matching ``pattern``: the name -> its groups as ints.

    Raises ``argparse.ArgumentTypeError`` naming ``form`` for any other name.
    """
    regex = re.compile(pattern)

    def parse(name: str) -> tuple[int, ...]:
        match = regex.fullmatch(name)
        if match is None:
            raise argparse.ArgumentTypeError(f"case {name!r} is not of the form {form}")
        return tuple(int(g) for g in match.groups())

    return parse


def add_cases_argument(ap: argparse.ArgumentParser, defaults, parse, form: str) -> None:
    """``--cases``: names that ``parse`` accepts (default: the DESIGN.md cases)."""
    ap.add_argument(
        "--cases",
        nargs="*",
        default=list(defaults),
        type=lambda name: parse(name) and name,
        help=f"{form} names (default: the DESIGN.md cases {', '.join(defaults)})",
    )
