"""The MJX backend (``backend="mjx"``) against the native one on ``arm7_reach``.

MJX computes in float32 here (no ``jax_enable_x64``), MuJoCo natively in float64
with float32 states between control steps; the stated tolerance is 1e-4 (rad and
rad/s) over a 10-step horizon in free space. ``make test`` installs mujoco-mjx
(the extra ``vimpc[mjx]``, at the installed mujoco's version), so the comparison runs
in the default suite (compiling MJX's step of the arm takes 20-40 s on this 2-core
CPU); where the package is missing it is skipped. The message without the package is
checked with the package hidden from the import system.
"""

import importlib.util
import subprocess
import sys

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("mujoco")

from vimpc.models import mujoco as backend  # noqa: E402
from vimpc.tasks import make_task  # noqa: E402

HAS_MJX = importlib.util.find_spec("mujoco.mjx") is not None
needs_mjx = pytest.mark.skipif(not HAS_MJX, reason="mujoco-mjx is not installed")
#: Largest |MJX - native| of a state entry over the horizon (see the module text).
TOLERANCE = 1e-4


@needs_mjx
def test_mjx_equals_native_on_a_short_horizon(key):
    task = make_task("arm7_reach", backend="mjx")
    native = make_task("arm7_reach")
    assert isinstance(task.oracle_model(), backend.MjxModel)
    rng = np.random.default_rng(0)
    # Small commands: 10 steps stay in free space (no contact, no joint limit).
    controls = jnp.asarray(rng.uniform(-0.5, 0.5, (3, 10, 7)), jnp.float32)
    state = task.initial_state(key)
    mjx_states, mjx_costs = eqx.filter_jit(task.problem(state).rollout)(key, controls)
    nat_states, nat_costs = eqx.filter_jit(native.problem(state).rollout)(key, controls)
    assert mjx_states.shape == nat_states.shape == (3, 1, 11, 14)
    assert mjx_states.dtype == jnp.float32
    np.testing.assert_allclose(
        np.asarray(mjx_states), np.asarray(nat_states), atol=TOLERANCE, rtol=0
    )
    np.testing.assert_allclose(np.asarray(mjx_costs), np.asarray(nat_costs), rtol=1e-3)


def test_an_unknown_backend_is_named():
    with pytest.raises(
        ValueError, match="backend must be one of native, mjx, got 'gpu'"
    ):
        make_task("arm7_reach", backend="gpu")
    with pytest.raises(ValueError, match="unknown MuJoCo backend 'gpu'"):
        backend.mjcf_model("x.xml", 1, "gpu")


def test_mjx_without_the_package_is_one_line(monkeypatch):
    # As if mujoco-mjx were not installed: importing mujoco.mjx raises ImportError.
    import mujoco

    monkeypatch.setitem(sys.modules, "mujoco.mjx", None)
    monkeypatch.delattr(mujoco, "mjx", raising=False)
    task = make_task("arm7_reach", backend="mjx")
    with pytest.raises(ValueError, match=r"needs the mujoco-mjx package.*vimpc\[mjx\]"):
        task.oracle_model()


@needs_mjx
def test_importing_mjx_prints_nothing_on_stdout():
    # mujoco-mjx prints "Failed to import warp" where Warp is missing; stdout is the
    # CLI's --json output, so import_mjx sends that to stderr. A fresh process, so
    # that mujoco.mjx is imported for the first time.
    code = "from vimpc.models.mujoco import import_mjx; import_mjx()"
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert run.stdout == ""
