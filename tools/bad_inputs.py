"""Run the CLI on bad inputs and print a markdown table of what each one gets.

    python tools/bad_inputs.py > docs/inputs.md

Each command runs as its own process (``python -m vimpc.cli``, with this checkout's
``src`` first on the path) in an empty temporary folder that holds one regular file,
``afile``; the table lists the command, its exit status and the lines it printed on
stderr. Every row should show exit status 2 and exactly one line.
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"

RUN = "run --task pointmass_wall --planner cem"
MPPI = "run --task pointmass_wall --planner mppi"
PLAN = "plan --task pointmass_wall --planner cem"
TRAIN = "train --task cartpole_swingup --planner cem"

CASES = [
    "run --task nope --planner cem",
    "run --task pointmass_wall --planner nope",
    f"{RUN} --set num_samples=abc",
    f"{RUN} --set num_samples=1.5",
    f"{RUN} --set planner.num_samples=true",
    f"{MPPI} --set temperature=hot",
    f"{MPPI} --set temperature=nan",
    f"{MPPI} --set temperature=-1",
    f"{RUN} --set update_std=yes",
    f"{RUN} --set fill=bogus",
    f"{RUN} --set num_samples=0",
    f"{RUN} --set task.episode_length=abc",
    f"{RUN} --set task.episode_length=0",
    f"{RUN} --set task.goal=1",
    f"{RUN} --set 'task.goal=(1, 2, 3)'",
    f"{RUN} --set task.nope=1",
    f"{RUN} --set nope=1",
    f"{RUN} --set action_dim=3",
    f"{RUN} --set novalue",
    f"{RUN} --episodes 0",
    f"{RUN} --seed -1",
    f"{RUN} --out afile/sub",
    f"{RUN} --out afile",
    f"{RUN} --out /proc/vimpc",
    f"{RUN} --out ''",
    "run --task halfcheetah --planner cem",
    "run --task nofile.py:task --planner cem",
    "run --task vimpc.tasks:nope --planner cem",
    "run --planner cem",
    "run --env Nope-v0 --planner cem",
    f"{PLAN} --set num_samples=abc",
    f"{PLAN} --format xyz",
    f"{PLAN} --out afile/x",
    "plan --env Pendulum-v1 --planner cem --set num_samples=x",
    f"{TRAIN} --set num_particles=abc",
    f"{TRAIN} --set train.learning_rate=fast",
    f"{TRAIN} --set num_samples=abc",
    f"{TRAIN} --set planner.num_samples=1.5",
    f"{TRAIN} --set task.episode_length=x",
    f"{TRAIN} --set hidden=abc",
    f"{TRAIN} --out afile/x",
    "train --resume nowhere",
    "describe nope",
    "reproduce nope",
    "reproduce smcp-toy --out afile/x",
    "demo --out afile",
    "bench --only nope",
    "bench --repeats 2",
    "sweep nofile.yaml",
    "sweep afile",
    "sweep afile --max-concurrent 0",
    "render --task pointmass_wall --planner cem --out a.gif",
    "render --task arm7_reach --planner cem --out a.txt",
    "render --task arm7_reach --planner cem --out a.gif --width 0",
    "run --task planar_nav --planner smc_sir --set proposal=sac:nowhere",
    "train --planner sac --env Nope-v0",
    "train --planner smcp --env Pendulum-v1 --set nope=1",
    "frobnicate",
]


HEADER = """\
# Bad inputs and what the CLI prints

Every row is a command that vimpc refuses before doing any work: its exit status and
the one line it prints on stderr (see
[cli.md](cli.md#conventions-shared-by-all-commands)). This file is the output of
`python tools/bad_inputs.py > docs/inputs.md`, which runs each command as its own
process in an empty temporary folder holding one regular file, `afile`, and exits with
status 1 if a row does not show exit status 2 and exactly one line. The reason in
the `--out /proc/vimpc` line is the one the operating system gives (this table was
made as root, where it is "No such file or directory"). `tests/test_cli_inputs.py`
checks the same kinds of input, and generated ones (hypothesis), in-process.
"""


def _code(text: str) -> str:
    # A markdown code span; one that holds backticks needs a longer fence.
    text = text.replace("|", "\\|").replace("\n", " ")
    return f"`` {text} ``" if "`" in text else f"`{text}`"


def main() -> int:
    """Run every case and print the table; the exit status is 1 if a row is off."""
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    rows, off = [], 0
    with tempfile.TemporaryDirectory() as folder:
        (Path(folder) / "afile").write_text("a regular file\n")
        for case in CASES:
            proc = subprocess.run(
                [sys.executable, "-m", "vimpc.cli", *shlex.split(case)],
                cwd=folder,
                env=env,
                capture_output=True,
                text=True,
                timeout=300,
            )
            lines = proc.stderr.strip().splitlines()
            bad = proc.returncode != 2 or len(lines) != 1 or "Traceback" in proc.stderr
            off += bad
            rows.append((case, proc.returncode, proc.stderr.strip()))
    print(HEADER)
    print("| # | command | exit | stderr |")
    print("|---|---|---|---|")
    for index, (case, code, err) in enumerate(rows, 1):
        print(f"| {index} | {_code('vimpc ' + case)} | {code} | {_code(err)} |")
    print()
    print(f"{len(rows)} inputs, {len(rows) - off} with exit status 2 and one line.")
    return 1 if off else 0


if __name__ == "__main__":
    raise SystemExit(main())
