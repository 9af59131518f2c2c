"""One MPC step is one XLA program without host round trips (docs/speed.md).

The controller's ``act`` (plan, shift, first action) of every registered planner is
lowered once; its StableHLO must contain no host callback, no infeed/outfeed and no
send/recv, so that a step runs on the device from start to end.
"""

import jax
import pytest

from vimpc.control import make_controller
from vimpc.planners import PLANNERS, accepted_kwargs, build_planner
from vimpc.tasks import make_task
from vimpc.tuning import tuned_settings

SMALL = {
    "num_samples": 16,
    "num_iterations": 2,
    "num_particles": 2,
    "samples_per_particle": 8,
    "warmstart_iterations": 2,
    "num_components": 2,
}
HOST_OPS = ("callback", "infeed", "outfeed", "stablehlo.send", "stablehlo.recv")


def host_ops(hlo_text: str) -> list[str]:
    """The host-communication ops named in a lowered program's text."""
    return [op for op in HOST_OPS if op in hlo_text]


def lowered_act(name: str) -> str:
    task = make_task("pointmass_obstacles")
    accepted = accepted_kwargs(PLANNERS[name])
    planner = build_planner(
        name,
        horizon=6,
        action_dim=task.action_dim,
        defaults=tuned_settings(task, name),
        overrides={k: v for k, v in SMALL.items() if k in accepted},
    )
    controller = make_controller(planner, task)
    state = controller.init(jax.random.key(0))
    observation = task.initial_state(jax.random.key(1))
    lowered = jax.jit(controller.act).lower(jax.random.key(2), state, observation)
    return lowered.as_text()


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_act_is_one_program_without_host_ops(name):
    assert host_ops(lowered_act(name)) == []


def test_host_ops_are_detected():
    # The check itself: a step that prints from the device is caught.
    def noisy(x):
        jax.debug.print("x = {}", x)
        return x + 1

    text = jax.jit(noisy).lower(1.0).as_text()
    assert "callback" in host_ops(text)


def test_step_memory_grows_with_the_horizon_only_by_control_sized_arrays():
    # XLA's own accounting of the compiled MPC step (MPPI, K = 1000, nx = 4, nu = 2):
    # each horizon step may add the control-shaped arrays ([K, nu]: noise, controls,
    # the scan's actions) and one [K] row of step costs, but no [K, nx] state per
    # step: the rollout's states stay in the scan carry. Temp memory is linear in H.
    from vimpc.experiments.bench_cases import _mppi_case

    num, nu, f32 = 1000, 2, 4
    temp = {}
    for horizon in (50, 100, 200):
        case = _mppi_case(num, horizon, quality_check=False)
        compiled = jax.jit(case.step_fn).lower(jax.random.key(0), case.carry).compile()
        temp[horizon] = compiled.memory_analysis().temp_size_in_bytes
    per_step = (temp[200] - temp[100]) / 100
    assert per_step == pytest.approx((temp[100] - temp[50]) / 50, rel=0.01)
    control_slice, cost_row = num * nu * f32, num * f32
    # 36 000 bytes per step with jaxlib 0.10.2; a kept state would add 16 000.
    assert per_step <= 4 * control_slice + cost_row
