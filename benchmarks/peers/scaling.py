"""vimpc's scaling sweeps with the peers' curves beside them (scaling.sh).

Runs ``vimpc bench --scaling --json`` (MPPI and PETS, time per MPC step against N
and against H), then each point's peer in its own process: pytorch_mppi with
``torch.compile`` (its faster mode on this machine) on the MPPI points and mbrl-lib
PETS with the tuned malloc settings of report.py on the PETS points (5 particles,
as vimpc's sweep). Writes ``scaling.json`` (both sets of points and the load average
while each ran), ``scaling.md`` (one table) and ``scaling.png`` (vimpc solid, peers
dashed; drawn by vimpc's own ``vimpc.plotting.scaling``) into ``--out`` (default
``runs/peers_scaling/<UTC time>``).

Standard library only; ``scaling.sh`` sets up both interpreters.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import subprocess
import sys
from pathlib import Path

from report import TUNED_MALLOC, LoadSampler, fmt_ms, git_commit, run_one

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
PETS_PARTICLES = 5  # vimpc.experiments.bench_scaling.PETS_PARTICLES


def vimpc_points(args: argparse.Namespace, out: Path, log) -> list[dict]:
    """The records of ``vimpc bench --scaling --json``, one per point."""
    argv = [args.vimpc_python, "-m", "vimpc", "bench", "--scaling", "--json"]
    argv += ["--out", str(out / "vimpc"), "--repeats", str(args.repeats)]
    argv += ["--quick"] if args.quick else []
    proc = subprocess.run(argv, capture_output=True, text=True, check=False)
    log.write(f"$ {' '.join(argv)} rc={proc.returncode}\n{proc.stderr[-4000:]}\n")
    if proc.returncode != 0:
        raise RuntimeError(f"vimpc bench --scaling failed: {proc.stderr[-500:]}")
    return [json.loads(ln) for ln in proc.stdout.splitlines() if ln.startswith("{")]


def peer_point(record: dict, args: argparse.Namespace, log) -> dict:
    """The peer's time on the point of one vimpc record."""
    n, h = record["N"], record["H"]
    common = ["--max-quiet-wait", "0", "--threads", str(args.threads)]
    if record["planner"] == "mppi":
        case = f"mppi_pointmass_k{n}_h{h}"
        script, env = "pytorch_mppi_pointmass.py", {}
        extra = ["--mode", "compile", "--skip-quality", "--timed", "20"]
        label = "pytorch_mppi compile"
    else:
        case = f"pets_cem_k{n}_p{PETS_PARTICLES}_h{h}"
        script, env = "mbrl_pets.py", dict(TUNED_MALLOC)
        extra = ["--timed", "3" if n * h > 100 * 100 else "5", "--peak-reps", "2"]
        label = "mbrl-lib tuned malloc"
    argv = [args.peers_python, str(HERE / script), "--cases", case, *common, *extra]
    with LoadSampler() as load:
        peer = run_one(argv, env, log)
    return {
        "label": label,
        "planner": record["planner"],
        "swept": record["swept"],
        "N": n,
        "H": h,
        "median_ms": peer["median_ms"],
        "load_1m_mean": sum(load.samples) / len(load.samples),
    }


def markdown(points: list[dict], peers: list[dict], meta: dict) -> str:
    """One table: each point's vimpc and peer medians and their ratio."""
    lines = [
        f"# Scaling: vimpc and its peers ({meta['started_utc']})",
        "",
        f"Command: `{meta['command']}`; vimpc commit {meta['commit']}; load average "
        f"(1 min) {meta['load_vimpc']:.2f} during vimpc's sweep, "
        f"{meta['load_peers']:.2f} (mean) during the peers'.",
        "",
        "| planner | swept | N | H | vimpc | peer | peer time | vimpc/peer |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for v, p in zip(points, peers, strict=True):
        lines.append(
            f"| {v['planner']} | {v['swept']} | {v['N']} | {v['H']} | "
            f"{fmt_ms(v['median_ms'])} | {p['label']} | {fmt_ms(p['median_ms'])} | "
            f"{v['median_ms'] / p['median_ms']:.2f} |"
        )
    return "\n".join(lines + [""])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="vimpc's --quick sweeps")
    ap.add_argument("--repeats", type=int, default=5, help="vimpc's timed steps")
    ap.add_argument("--threads", type=int, default=2, help="torch threads of the peers")
    ap.add_argument("--out", default=None)
    ap.add_argument("--vimpc-python", required=True)
    ap.add_argument("--peers-python", required=True)
    args = ap.parse_args()
    started = dt.datetime.now(dt.UTC)
    out = (
        Path(args.out)
        if args.out
        else (ROOT / "runs" / "peers_scaling" / started.strftime("%Y%m%dT%H%M%SZ"))
    )
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "scaling.log", "w") as log:
        with LoadSampler() as load_vimpc:
            points = vimpc_points(args, out, log)
        peers = []
        for record in points:
            peers.append(peer_point(record, args, log))
            print(
                f"{record['planner']} N={record['N']} H={record['H']}: vimpc "
                f"{fmt_ms(record['median_ms'])}, {peers[-1]['label']} "
                f"{fmt_ms(peers[-1]['median_ms'])}",
                flush=True,
            )
    meta = {
        "started_utc": started.isoformat(timespec="seconds"),
        "command": " ".join(["benchmarks/peers/scaling.sh", *sys.argv[1:]]),
        "commit": git_commit(),
        "load_vimpc": sum(load_vimpc.samples) / len(load_vimpc.samples),
        "load_peers": sum(p["load_1m_mean"] for p in peers) / len(peers),
    }
    tmp = out / "scaling.json.tmp"
    tmp.write_text(json.dumps({"meta": meta, "vimpc": points, "peers": peers}))
    os.replace(tmp, out / "scaling.json")
    (out / "scaling.md").write_text(markdown(points, peers, meta))
    plot = (
        "import json, sys; from vimpc.plotting.scaling import scaling_figure; "
        "d = json.load(open(sys.argv[1])); "
        "print(scaling_figure(d['vimpc'], sys.argv[2], peers=d['peers']))"
    )
    subprocess.run(
        [
            args.vimpc_python,
            "-c",
            plot,
            str(out / "scaling.json"),
            str(out / "scaling.png"),
        ],
        check=True,
    )
    print((out / "scaling.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
