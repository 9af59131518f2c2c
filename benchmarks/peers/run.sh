#!/usr/bin/env bash
# Times the peer libraries on the DESIGN.md section 6 cases. Prints one JSON object per case
# on stdout (progress goes to stderr) and appends the same lines to runs/peers.jsonl here.
# Extra arguments are passed to both scripts (e.g. --threads 1, --max-quiet-wait 0).
#
# PEERS_AUTOGROUP_NICE=-20 ./run.sh runs the benchmark in its own session (setsid) whose
# scheduler autogroup gets that nice value, so it keeps its 2 cores while other sessions load
# the shared machine (root only; every record notes it in "autogroup").
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
if [ -n "${PEERS_AUTOGROUP_NICE:-}" ] && [ -z "${_PEERS_IN_OWN_SESSION:-}" ]; then
  exec env _PEERS_IN_OWN_SESSION=1 setsid --wait bash "$HERE/run.sh" "$@"
fi
if [ -n "${PEERS_AUTOGROUP_NICE:-}" ]; then
  echo "$PEERS_AUTOGROUP_NICE" > /proc/self/autogroup
  echo "autogroup: $(cat /proc/self/autogroup)" >&2
fi
"$HERE/setup.sh" >&2
PY="$HERE/.venv/bin/python"
mkdir -p "$HERE/runs"
OUT="$HERE/runs/peers.jsonl"
cd "$HERE"
echo "pytorch_mppi point-mass cases ..." >&2
"$PY" pytorch_mppi_pointmass.py "$@" | tee -a "$OUT"
echo "mbrl-lib PETS cases ..." >&2
"$PY" mbrl_pets.py "$@" | tee -a "$OUT"
