"""Every registry planner plans one MPC step on the MuJoCo tasks of Lambert et al.

One jitted ``act`` per (planner, task) at tiny settings from the start state,
planning with the simulator (``mujoco.rollout`` through ``jax.pure_callback``):
a finite action in [-1, 1] of the task's shape. SV-TrajOpt differentiates the model,
which a host simulator cannot: it gets the one-line error instead. The default suite
runs the rows of ``svmpc-arm`` and one planner of each other family on
``arm7_reach`` (and SV-TrajOpt's refusal), and the four planners of
``svmpc-halfcheetah`` on ``stochastic_halfcheetah``; the other pairs are in the slow
suite (each compile takes 6-9 s on two cores; every planner runs in the default suite
on the other tasks, tests/planners/test_contract.py).
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("gymnasium")

from vimpc import control  # noqa: E402
from vimpc.planners import PLANNERS, accepted_kwargs, build_planner  # noqa: E402
from vimpc.tasks import make_task  # noqa: E402
from vimpc.tuning import tuned_settings  # noqa: E402

TINY = {
    "horizon": 3,
    "num_samples": 4,
    "num_iterations": 1,
    "num_particles": 2,
    "samples_per_particle": 2,
    "warmstart_iterations": 1,
    "num_components": 2,
    "refine_iterations": 1,
}
NEEDS_GRADIENTS = {"svtrajopt"}
#: The rows of svmpc-halfcheetah: in the default suite on stochastic_halfcheetah.
CHEETAH_DEFAULT = {"svmpc", "svmpc_plc", "mppi_fixed_cov", "cem"}
#: The rows of svmpc-arm, one planner of each other family, and the refusal.
ARM_DEFAULT = {"svmpc", "mppi_fixed_cov", "cem", "paets", "smc_sir", "svtrajopt"}
DEFAULT = {"arm7_reach": ARM_DEFAULT, "stochastic_halfcheetah": CHEETAH_DEFAULT}
CASES = [
    pytest.param(
        task, name, marks=() if name in DEFAULT[task] else pytest.mark.slow
    )
    for task in ("arm7_reach", "stochastic_halfcheetah")
    for name in sorted(PLANNERS)
]


@pytest.mark.parametrize("task_name, name", CASES)
def test_one_step(task_name, name, key):
    task = make_task(task_name)
    accepted = accepted_kwargs(PLANNERS[name])
    planner = build_planner(
        name,
        horizon=task.horizon,
        action_dim=task.action_dim,
        defaults=tuned_settings(task, name),
        overrides={k: v for k, v in TINY.items() if k in accepted},
    )
    controller = control.make_controller(planner, task)
    observation = jnp.asarray(task.make_env().reset(key))
    act = eqx.filter_jit(controller.act)
    if name in NEEDS_GRADIENTS:
        with pytest.raises(ValueError, match="has no gradients"):
            act(key, controller.init(key), observation, task.oracle_model())
        return
    action, _, info = act(key, controller.init(key), observation, task.oracle_model())
    assert action.shape == (task.action_dim,) and action.dtype == jnp.float32
    assert np.all(np.isfinite(np.asarray(action)))
    assert np.all(np.abs(np.asarray(action)) <= 1.0)
    assert int(info.num_finite) > 0
