#!/usr/bin/env bash
# Times the peer libraries on the DESIGN.md section 6 cases. Prints one JSON object per case
# on stdout (progress goes to stderr) and appends the same lines to runs/peers.jsonl here.
# Extra arguments are passed to both scripts (e.g. --threads 1, --max-quiet-wait 0).
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
"$HERE/setup.sh" >&2
PY="$HERE/.venv/bin/python"
mkdir -p "$HERE/runs"
OUT="$HERE/runs/peers.jsonl"
cd "$HERE"
echo "pytorch_mppi point-mass cases ..." >&2
"$PY" pytorch_mppi_pointmass.py "$@" | tee -a "$OUT"
echo "mbrl-lib PETS cases ..." >&2
"$PY" mbrl_pets.py "$@" | tee -a "$OUT"
