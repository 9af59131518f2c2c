"""The sample axis sharded over forced host devices equals the unsharded planner."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SCRIPT = textwrap.dedent(
    """
    import jax, jax.numpy as jnp, numpy as np
    from vimpc.distributions import gaussian
    from vimpc import optimality as opt
    from vimpc.planners.sampling import sampling_planner
    from vimpc.sharding import sample_sharding
    from vimpc.tasks import make_task

    assert len(jax.devices()) == 4, jax.devices()
    task = make_task("pointmass_obstacles")
    problem = task.problem(task.initial_state(jax.random.key(0)))

    def planner(sharding):
        return sampling_planner(
            distribution=gaussian(horizon=4, action_dim=task.action_dim),
            transform=opt.exponential(temperature=0.5),
            num_samples=64,
            num_iterations=2,
            sample_sharding=sharding,
        )

    outs = []
    for sharding in (None, sample_sharding()):
        p = planner(sharding)
        args = (jax.random.key(3), p.init(jax.random.key(1)), problem)
        compiled = jax.jit(p.plan).lower(*args).compile()
        outs.append(jax.tree.map(np.asarray, compiled(*args)))
        # Split samples need their weights summed across the devices.
        text = compiled.as_text()
        print("sharded program" if "all-reduce" in text else "unsharded program")
    for a, b in zip(jax.tree.leaves(outs[0]), jax.tree.leaves(outs[1]), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    print("EQUAL")
    """
)


def test_sharded_equals_unsharded():
    # Forced host devices must be set before JAX starts: a subprocess of its own.
    env = {
        **os.environ,
        "XLA_FLAGS": "--xla_force_host_platform_device_count=4",
        "JAX_PLATFORMS": "cpu",
        "PYTHONPATH": str(ROOT / "src"),
    }
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.split()
    assert "EQUAL" in lines
    # The check can fail: the second program really is split over the 4 devices.
    assert proc.stdout.splitlines()[:2] == ["unsharded program", "sharded program"]
