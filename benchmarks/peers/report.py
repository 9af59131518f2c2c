"""One table of vimpc against its peers on every DESIGN.md section 6 case (report.sh).

For each case the contestants run alternately, round after round, each in its own
process: ``vimpc bench --only CASE --json`` and, where the case has a peer,
pytorch_mppi (eager and ``torch.compile``) or mbrl-lib PETS (glibc malloc at its
defaults and tuned with ``MALLOC_MMAP_THRESHOLD_``/``MALLOC_TRIM_THRESHOLD_``). The
timed calls of all rounds are pooled; the table gives each contestant's median, the
spread of its per-round medians, the ratio vimpc / peer of the medians (below 1:
vimpc is faster) and the 1-minute load average sampled while the case ran.

Writes ``report.md`` and ``report.json`` into ``--out`` (default
``runs/peers_report/<UTC time>`` under the repository root) and prints the markdown.
Standard library only, so any Python 3.11 runs it; ``report.sh`` sets it up.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent

#: glibc malloc tuning of the "tuned" mbrl-lib rows: no mmap/munmap per large tensor
#: (32 MiB is the largest threshold glibc accepts on 64-bit) and no heap trimming.
TUNED_MALLOC = {
    "MALLOC_MMAP_THRESHOLD_": "33554432",
    "MALLOC_TRIM_THRESHOLD_": "4294967296",
}

# case: (peer family or None, timed calls full, timed calls quick, rounds full, quick).
# A family "vimpc:CASE" alternates the case with vimpc's own CASE in the same row, so
# that their ratio (PaETS over PETS, bfloat16 over float32) does not depend on how
# the machine's speed drifts between rows (docs/speed.md).
CASES: dict[str, tuple[str | None, int, int, int, int]] = {
    "mppi_pointmass_k1000_h30": ("pytorch_mppi", 50, 20, 3, 1),
    "mppi_pointmass_k4096_h64": ("pytorch_mppi", 30, 20, 3, 1),
    "pets_cem_k100_p5_h30": ("mbrl", 20, 5, 3, 1),
    "pets_cem_k500_p20_h30": ("mbrl", 5, 3, 2, 1),
    "paets_k500_p20_h30": ("vimpc:pets_cem_k500_p20_h30", 5, 3, 2, 1),
    # bfloat16 matmuls: against vimpc's float32 case in the same row, and below with
    # the float32 case's mbrl-lib row.
    "pets_cem_k100_p5_h30_bf16": ("vimpc:pets_cem_k100_p5_h30", 20, 5, 3, 1),
    "pets_cem_k500_p20_h30_bf16": ("vimpc:pets_cem_k500_p20_h30", 5, 3, 2, 1),
    "svmpc_planar_nav": (None, 50, 20, 2, 1),
    "svmpc_planar_nav_peer_setting": (None, 50, 20, 2, 1),
    "smc_sir_pointmass_wall": (None, 50, 20, 2, 1),
}


class LoadSampler:
    """Samples the 1-minute load average every ``period_s`` in a background thread."""

    def __init__(self, period_s: float = 2.0):
        self.period_s = period_s
        self.samples: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.samples.append(os.getloadavg()[0])
            self._stop.wait(self.period_s)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.samples.append(os.getloadavg()[0])
        return False


def contestants(family: str | None) -> list[str]:
    """The contestant labels of a case: vimpc first, then its peers."""
    if family == "pytorch_mppi":
        return ["vimpc", "pytorch_mppi eager", "pytorch_mppi compile"]
    if family == "mbrl":
        return ["vimpc", "mbrl default malloc", "mbrl tuned malloc"]
    if family and family.startswith("vimpc:"):
        return ["vimpc", f"vimpc {family.split(':', 1)[1]}"]
    return ["vimpc"]


def command(
    label: str, case: str, timed: int, args: argparse.Namespace
) -> tuple[list[str], dict]:
    """The argv and extra environment of one contestant's run on one case."""
    env = {}
    if label == "vimpc" or label.startswith("vimpc "):
        if label != "vimpc":
            case = label.split(" ", 1)[1]  # vimpc's own case of the same row
        argv = [args.vimpc_python, "-m", "vimpc", "bench", "--only", case, "--json"]
        argv += ["--repeats", str(max(timed, 5))]
        if args.noise_generator:
            env["VIMPC_NOISE_GENERATOR"] = args.noise_generator
        # A cache of the report's own: round 1 compiles, later rounds load.
        env["VIMPC_COMPILATION_CACHE"] = str(args.cache_dir)
        return argv, env
    common = ["--cases", case, "--timed", str(timed), "--max-quiet-wait", "0"]
    common += ["--threads", str(args.threads)]
    if label.startswith("pytorch_mppi"):
        mode = label.split()[-1]
        argv = [args.peers_python, str(HERE / "pytorch_mppi_pointmass.py"), *common]
        return argv + ["--mode", mode, "--skip-quality"], env
    argv = [args.peers_python, str(HERE / "mbrl_pets.py"), *common, "--peak-reps", "5"]
    if label == "mbrl tuned malloc":
        env.update(TUNED_MALLOC)
    return argv, env


def run_one(argv: list[str], extra_env: dict, log) -> dict:
    """Run one contestant; its last JSON line on stdout is the record."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    env.update(extra_env)
    start = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True, env=env, check=False)
    wall = time.perf_counter() - start
    log.write(f"$ {' '.join(argv)}  (env {extra_env}) rc={proc.returncode}\n")
    log.write(proc.stderr[-4000:] + "\n")
    log.flush()
    if proc.returncode != 0:
        raise RuntimeError(
            f"{argv[1:4]} failed with exit {proc.returncode}: "
            f"{proc.stderr.strip().splitlines()[-1:] or ['?']}"
        )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    record = json.loads(lines[-1])
    record["process_wall_s"] = wall
    return record


def median(xs: list[float]) -> float:
    return float(statistics.median(xs))


def fmt_ms(ms: float | None) -> str:
    if ms is None:
        return "—"
    if ms >= 1000:
        return f"{ms / 1000:.3g} s"
    return f"{ms:.3g} ms"


def summarise(case: str, runs: dict[str, list[dict]], load: list[float]) -> dict:
    """Pooled medians, per-round spread and ratios of one case."""
    out = {"case": case, "contestants": {}, "load_1m": {}}
    for label, records in runs.items():
        times = [t for r in records for t in r["times_ms"]]
        per_round = [median(r["times_ms"]) for r in records]
        entry = {
            "median_ms": median(times),
            "round_medians_ms": per_round,
            "n_timed": len(times),
            "rounds": len(records),
        }
        if all("compile_s" in r for r in records):
            entry["compile_s_rounds"] = [r["compile_s"] for r in records]
        for field in ("compile_s", "flop_bound_ms", "peak_gflops", "final_dist"):
            values = [r[field] for r in records if r.get(field) is not None]
            if values:
                entry[field] = median(values)
        out["contestants"][label] = entry
    out["load_1m"] = {
        "mean": sum(load) / len(load),
        "min": min(load),
        "max": max(load),
    }
    vimpc = out["contestants"]["vimpc"]["median_ms"]
    out["ratios_vimpc_over_peer"] = {
        label: vimpc / entry["median_ms"]
        for label, entry in out["contestants"].items()
        if label != "vimpc"
    }
    bound = out["contestants"]["vimpc"].get("flop_bound_ms")
    if bound:
        out["vimpc_over_flop_bound"] = vimpc / bound
    return out


def markdown(summaries: list[dict], meta: dict) -> str:
    lines = [
        f"# vimpc against its peers ({meta['started_utc']})",
        "",
        f"Command: `{meta['command']}`. Machine: {meta['cpu']}, {meta['nproc']} cores; "
        f"vimpc commit {meta['commit']}. Times are medians of the pooled timed calls "
        "of all rounds; `spread` is the range of the per-round medians; `vimpc/peer` "
        "is the ratio of the medians (below 1: vimpc is faster). `load` is the 1-minute "
        "load average while the case ran (mean, max): above about 0.5 on this machine, "
        "other jobs shared the cores and the row is not a clean result.",
        "",
        "| case | vimpc | spread | peer | peer time | spread | vimpc/peer | load (mean, max) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for s in summaries:
        v = s["contestants"]["vimpc"]
        load = f"{s['load_1m']['mean']:.2f}, {s['load_1m']['max']:.2f}"
        spread_v = "–".join(
            fmt_ms(x) for x in (min(v["round_medians_ms"]), max(v["round_medians_ms"]))
        )
        peers = [lbl for lbl in s["contestants"] if lbl != "vimpc"]
        if not peers:
            lines.append(
                f"| `{s['case']}` | {fmt_ms(v['median_ms'])} | {spread_v} | — | — | — | — | {load} |"
            )
        for label in peers:
            p = s["contestants"][label]
            spread_p = "–".join(
                fmt_ms(x)
                for x in (min(p["round_medians_ms"]), max(p["round_medians_ms"]))
            )
            ratio = s["ratios_vimpc_over_peer"][label]
            lines.append(
                f"| `{s['case']}` | {fmt_ms(v['median_ms'])} | {spread_v} | {label} | "
                f"{fmt_ms(p['median_ms'])} | {spread_p} | {ratio:.2f} | {load} |"
            )
    lines += [
        "",
        "Ensemble cases against their FLOP bound: 264 kFLOP per row-step at the "
        "float32 matmul rate (2048 x 2048) that `vimpc bench` measured with JAX in the "
        "same process; the rate torch measured in the mbrl-lib processes is beside it.",
        "",
        "| case | vimpc | FLOP bound | JAX matmul rate | vimpc / bound "
        "| torch matmul rate | mbrl-lib (tuned) / bound |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in summaries:
        v = s["contestants"]["vimpc"]
        if "flop_bound_ms" not in v:
            continue
        torch_rate, peer_frac = "—", "—"
        peer = s["contestants"].get("mbrl tuned malloc")
        if peer and "peak_gflops" in peer:
            torch_rate = f"{peer['peak_gflops']:.0f} GFLOP/s"
            peer_frac = f"{peer['median_ms'] / peer['flop_bound_ms']:.2f}"
        lines.append(
            f"| `{s['case']}` | {fmt_ms(v['median_ms'])} | "
            f"{fmt_ms(v['flop_bound_ms'])} | {v['peak_gflops']:.0f} GFLOP/s | "
            f"{s['vimpc_over_flop_bound']:.2f} | {torch_rate} | {peer_frac} |"
        )
    by_case = {s["case"]: s for s in summaries}
    paets = by_case.get("paets_k500_p20_h30")
    paired = "vimpc pets_cem_k500_p20_h30"
    if paets and paired in paets["contestants"]:
        over = paets["ratios_vimpc_over_peer"][paired] - 1
        lines += [
            "",
            f"PaETS over PETS at k500/p20, alternating in one row: {100 * over:+.1f} %.",
        ]
    for case in ("pets_cem_k100_p5_h30", "pets_cem_k500_p20_h30"):
        row = by_case.get(case + "_bf16")
        if row and f"vimpc {case}" in row["contestants"]:
            bf16 = row["contestants"]["vimpc"]["median_ms"]
            text = (
                f"`{case}` with bfloat16 matmuls: {fmt_ms(bf16)}, "
                f"{row['ratios_vimpc_over_peer'][f'vimpc {case}']:.2f} of float32 "
                "(alternating in one row)"
            )
            base = by_case.get(case, {"contestants": {}})["contestants"]
            if "mbrl tuned malloc" in base:
                text += (
                    f", {bf16 / base['mbrl tuned malloc']['median_ms']:.2f} of "
                    "mbrl-lib (tuned malloc, float32)"
                )
            lines += ["", text + "."]
    rounds_text = []
    for s in summaries:
        per_round = s["contestants"]["vimpc"].get("compile_s_rounds")
        if per_round:
            rounds_text.append(
                f"`{s['case']}` " + " / ".join(f"{t:.2f}" for t in per_round) + " s"
            )
    lines += [
        "",
        "vimpc `compile_s` per case, round by round (the persistent compilation cache "
        "starts empty in the report's folder: round 1 compiles, later rounds load "
        "the program from the cache): " + ", ".join(rounds_text) + ".",
    ]
    lines += ["", f"Wall time of the whole report: {meta['wall_s'] / 60:.1f} min.", ""]
    return "\n".join(lines)


def user_args(argv: list[str]) -> list[str]:
    """The arguments a user gave report.sh (without the interpreters it adds)."""
    out, skip = [], False
    for arg in argv:
        if skip:
            skip = False
        elif arg in ("--vimpc-python", "--peers-python"):
            skip = True
        else:
            out.append(arg)
    return out


def git_commit() -> str:
    try:
        out = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        )
        dirty = subprocess.run(
            ["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
        return out.stdout.strip() + ("+dirty" if dirty else "")
    except Exception:  # noqa: BLE001 - best effort
        return "unknown"


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--quick", action="store_true", help="1 round, fewer timed calls (~5 min)"
    )
    ap.add_argument(
        "--rounds", type=int, default=None, help="override the rounds per case"
    )
    ap.add_argument("--cases", nargs="*", default=list(CASES), choices=list(CASES))
    ap.add_argument("--threads", type=int, default=2, help="torch threads of the peers")
    ap.add_argument(
        "--out", default=None, help="output folder (default runs/peers_report/<time>)"
    )
    ap.add_argument("--vimpc-python", required=True)
    ap.add_argument("--peers-python", required=True)
    ap.add_argument(
        "--noise-generator",
        default=None,
        choices=["fast", "threefry", "philox"],
        help="VIMPC_NOISE_GENERATOR for the vimpc runs (default: vimpc's default)",
    )
    args = ap.parse_args()
    if args.rounds is not None and args.rounds < 1:
        ap.error(f"--rounds must be >= 1, got {args.rounds}")
    started = dt.datetime.now(dt.UTC)
    out = (
        Path(args.out)
        if args.out
        else ROOT / "runs" / "peers_report" / started.strftime("%Y%m%dT%H%M%SZ")
    )
    out.mkdir(parents=True, exist_ok=True)
    args.cache_dir = out / "jax_cache"
    t_start = time.perf_counter()
    summaries = []
    raw = {}
    with open(out / "log.txt", "w") as log:
        for case in args.cases:
            family, timed_full, timed_quick, rounds_full, rounds_quick = CASES[case]
            timed = timed_quick if args.quick else timed_full
            rounds = args.rounds or (rounds_quick if args.quick else rounds_full)
            labels = contestants(family)
            runs: dict[str, list[dict]] = {label: [] for label in labels}
            with LoadSampler() as load:
                for r in range(rounds):
                    # Alternate the order too, so that neither side always runs first.
                    order = labels if r % 2 == 0 else labels[::-1]
                    for label in order:
                        argv, env = command(label, case, timed, args)
                        print(
                            f"[{time.perf_counter() - t_start:6.0f} s] {case} round {r + 1}/{rounds}: {label}",
                            file=sys.stderr,
                            flush=True,
                        )
                        rec = run_one(argv, env, log)
                        rec["round"] = r
                        rec["load_1m_after"] = os.getloadavg()[0]
                        runs[label].append(rec)
            raw[case] = runs
            summaries.append(summarise(case, runs, load.samples))
            # Kept after every case, so that an interrupted report loses little.
            (out / "partial.json").write_text(
                json.dumps({"summaries": summaries, "records": raw}, indent=1)
            )
    meta = {
        "started_utc": started.isoformat(timespec="seconds"),
        "command": " ".join(["benchmarks/peers/report.sh", *user_args(sys.argv[1:])]),
        "cpu": cpu_name(),
        "nproc": os.cpu_count(),
        "commit": git_commit(),
        "quick": args.quick,
        "wall_s": time.perf_counter() - t_start,
        "tuned_malloc": TUNED_MALLOC,
    }
    text = markdown(summaries, meta)
    (out / "report.md").write_text(text)
    (out / "report.json").write_text(
        json.dumps({"meta": meta, "summaries": summaries, "records": raw}, indent=1)
    )
    print(text)
    print(f"written: {out / 'report.md'}, {out / 'report.json'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
