#!/usr/bin/env bash
# One table of vimpc against its peers on every DESIGN.md section 6 case (docs/speed.md).
#
#   benchmarks/peers/report.sh            # full report, about 20 min on a 2-core CPU
#   benchmarks/peers/report.sh --quick    # 1 round, fewer timed calls, about 5 min
#   benchmarks/peers/report.sh --cases pets_cem_k100_p5_h30 --rounds 2
#
# Sets up the peers' venv (setup.sh), then runs report.py: every case's contestants
# alternately, each in its own process, and writes report.md + report.json under
# runs/peers_report/<UTC time>/ (or --out DIR). vimpc runs from this clone's src/ with
# VIMPC_PYTHON (default: the clone's .venv/bin/python, made by `make .venv/.installed`).
# Run it on an idle machine: the table notes the load average of every row.
set -euo pipefail
exec "$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)/_run.sh" report.py "$@"
