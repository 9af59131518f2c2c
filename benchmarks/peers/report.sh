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
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$HERE/../.." && pwd)"
VIMPC_PY="${VIMPC_PYTHON:-$ROOT/.venv/bin/python}"
if [ ! -x "$VIMPC_PY" ]; then
  echo "report.sh: no vimpc Python at $VIMPC_PY; run 'make .venv/.installed' in $ROOT or set VIMPC_PYTHON" >&2
  exit 2
fi
"$HERE/setup.sh" >&2
export PYTHONPATH="$ROOT/src${PYTHONPATH:+:$PYTHONPATH}"
exec "$HERE/.venv/bin/python" "$HERE/report.py" \
  --vimpc-python "$VIMPC_PY" --peers-python "$HERE/.venv/bin/python" "$@"
