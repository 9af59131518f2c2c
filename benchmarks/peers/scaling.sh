#!/usr/bin/env bash
# vimpc bench --scaling with the peers' curves beside it (docs/speed.md).
#
#   benchmarks/peers/scaling.sh --quick   # vimpc's quick sweeps, about 10 min on 2 cores
#   benchmarks/peers/scaling.sh           # the full sweeps (N up to 16k, H up to 200)
#
# Sets up the peers' venv (setup.sh), then runs scaling.py: vimpc's sweeps, then each
# point's peer (pytorch_mppi compile on MPPI, mbrl-lib PETS with tuned malloc on PETS),
# and writes scaling.json, scaling.md and scaling.png under
# runs/peers_scaling/<UTC time>/ (or --out DIR). VIMPC_PYTHON as for report.sh.
# Run it on an idle machine: the table notes the load average.
set -euo pipefail
exec "$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)/_run.sh" scaling.py "$@"
