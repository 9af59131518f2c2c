#!/usr/bin/env bash
# Shared by report.sh and scaling.sh: sets up the peers' venv (setup.sh) and runs
# benchmarks/peers/SCRIPT with vimpc from this clone's src/ on VIMPC_PYTHON (default:
# the clone's .venv/bin/python, made by `make .venv/.installed`).
#
#   benchmarks/peers/_run.sh SCRIPT.py [ARGS...]
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$HERE/../.." && pwd)"
SCRIPT="$1"
shift
VIMPC_PY="${VIMPC_PYTHON:-$ROOT/.venv/bin/python}"
if [ ! -x "$VIMPC_PY" ]; then
  echo "${SCRIPT%.py}.sh: no vimpc Python at $VIMPC_PY; run 'make .venv/.installed' in $ROOT or set VIMPC_PYTHON" >&2
  exit 2
fi
"$HERE/setup.sh" >&2
export PYTHONPATH="$ROOT/src${PYTHONPATH:+:$PYTHONPATH}"
exec "$HERE/.venv/bin/python" "$HERE/$SCRIPT" \
  --vimpc-python "$VIMPC_PY" --peers-python "$HERE/.venv/bin/python" "$@"
