#!/usr/bin/env bash
# GPU figures in one short run (docs/speed.md): installs the CUDA build of JAX into
# its own venv, runs `vimpc bench` on the GPU, then reruns the same cases on the CPU of
# the same machine, and writes both as JSON lines under runs/gpu/<UTC time>/.
#
#   benchmarks/gpu.sh                       # all cases, 10 timed steps each
#   REPEATS=20 CASES="pets_cem_k500_p20_h30 paets_k500_p20_h30" benchmarks/gpu.sh
#   WHEELS=/path/to/wheels benchmarks/gpu.sh   # offline: pip --no-index --find-links
#
# The JAX version is the one vimpc's own environment has (JAX_VERSION overrides it),
# so that the GPU and CPU runs differ only in the device.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$HERE/.." && pwd)"
PY="${PYTHON:-python3}"
VENV="${GPU_VENV:-$ROOT/.venv-gpu}"
REPEATS="${REPEATS:-10}"
OUT="$ROOT/runs/gpu/$(date -u +%Y%m%dT%H%M%SZ)"
mkdir -p "$OUT"
JAX_VERSION="${JAX_VERSION:-$("$PY" -c 'import jax; print(jax.__version__)' 2>/dev/null || echo "")}"
PIP_OPTS=()
if [ -n "${WHEELS:-}" ]; then PIP_OPTS=(--no-index --find-links "$WHEELS"); fi
if [ ! -x "$VENV/bin/python" ]; then
  "$PY" -m venv "$VENV"
fi
SPEC="jax[cuda12]${JAX_VERSION:+==$JAX_VERSION}"
"$VENV/bin/pip" install -q "${PIP_OPTS[@]}" "$SPEC" equinox optax numpy
"$VENV/bin/pip" install -q "${PIP_OPTS[@]}" --no-deps -e "$ROOT"
export PYTHONPATH="$ROOT/src"
"$VENV/bin/python" - <<'PY' | tee "$OUT/devices.txt"
import jax
print("jax", jax.__version__, "devices:", jax.devices())
assert jax.devices()[0].platform == "gpu", "no GPU visible to JAX"
PY
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv | tee -a "$OUT/devices.txt" || true
ARGS=(--repeats "$REPEATS" --json)
CASE_LIST="${CASES:-$("$VENV/bin/python" -c 'from vimpc.experiments.bench import CASES; print(" ".join(sorted(CASES)))')}"
for case in $CASE_LIST; do
  echo "gpu: $case" >&2
  "$VENV/bin/python" -m vimpc bench --only "$case" "${ARGS[@]}" | tee -a "$OUT/gpu.jsonl"
  echo "cpu: $case" >&2
  JAX_PLATFORMS=cpu "$VENV/bin/python" -m vimpc bench --only "$case" "${ARGS[@]}" | tee -a "$OUT/cpu.jsonl"
done
echo "written: $OUT/gpu.jsonl $OUT/cpu.jsonl" >&2
