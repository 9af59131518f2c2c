#!/usr/bin/env bash
# Creates benchmarks/peers/.venv with the peer libraries (pytorch_mppi, mbrl-lib) that vimpc
# is timed against (DESIGN.md section 6). Separate from the vimpc environment on purpose:
# peers never become vimpc dependencies. Idempotent: does nothing if the venv already works.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
VENV="$HERE/.venv"
PY="${PYTHON:-python3}"

check() {
  "$VENV/bin/python" - <<'PY'
import sys
assert sys.version_info[:2] == (3, 11), sys.version
import torch
assert torch.__version__.split("+")[0] == "2.13.0", torch.__version__
from pytorch_mppi import MPPI  # noqa: F401
from mbrl.models import GaussianMLP, ModelEnv, OneDTransitionRewardModel  # noqa: F401
from mbrl.planning import CEMOptimizer, TrajectoryOptimizerAgent  # noqa: F401
from mbrl.planning import create_trajectory_optim_agent_for_model  # noqa: F401
PY
}

if [ -x "$VENV/bin/python" ] && check 2>/dev/null; then
  echo "peers venv OK: $VENV" >&2
  exit 0
fi

"$PY" -c 'import sys; assert sys.version_info[:2] == (3, 11), "need Python 3.11, got %s" % sys.version'
rm -rf "$VENV"
"$PY" -m venv "$VENV"
"$VENV/bin/pip" install --quiet -r "$HERE/requirements.txt"
"$VENV/bin/pip" install --quiet --no-deps -r "$HERE/requirements-nodeps.txt"
check
echo "peers venv ready: $VENV" >&2
