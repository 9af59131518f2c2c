"""Why the arm trials that get past the trap stop short of the goal (docs/mujoco.md).

Usage: ``python tools/arm_reach.py TRAJECTORIES.npz [ROW]``, where the file is the
``trajectories.npz`` of ``vimpc reproduce svmpc-arm`` (or of ``run_arm``) and ROW
one of its arrays (default ``svmpc``).

For every trial whose final end effector is past the obstacles
(``Arm7Reach.past_obstacles``) it prints the final distance to the goal, the joints
within 0.05 rad of a limit and the largest joint speed, then solves the inverse
kinematics of the goal from that final configuration (projected gradient descent on
``||fk(q) - g||^2`` inside the joint limits, a local method like the planners) and
reports how deep the nearest solution would be inside an obstacle (MuJoCo's contact
distance, negative = penetration). For comparison it solves the same problem from
the start configuration with the base joint turned towards the goal.
"""

from __future__ import annotations

import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from vimpc.tasks import make_task
from vimpc.tasks.arm import forward_kinematics


def main(path: str, row: str = "svmpc") -> None:
    """Print the diagnosis of the module docstring for one row of one run."""
    task = make_task("arm7_reach")
    model = mujoco.MjModel.from_xml_path(task.model_path)
    nq = task.action_dim
    low = jnp.asarray(model.jnt_range[:nq, 0])
    high = jnp.asarray(model.jnt_range[:nq, 1])
    goal = jnp.asarray(task.goal)

    @jax.jit
    def inverse_kinematics(q):
        def error(q):
            return jnp.sum((forward_kinematics(task.chain, q) - goal) ** 2)

        def body(q, _):
            return jnp.clip(q - 0.5 * jax.grad(error)(q), low, high), None

        q, _ = jax.lax.scan(body, q, None, length=3000)
        return q, jnp.sqrt(error(q))

    def deepest_contact(q) -> float:
        data = mujoco.MjData(model)
        data.qpos[:nq] = np.asarray(q)
        mujoco.mj_forward(model, data)
        return min([c.dist for c in data.contact[: data.ncon]] + [0.0])

    states = np.load(path)[row]
    escaped = np.asarray(jax.vmap(task.past_obstacles)(jnp.asarray(states)))
    print(f"{row}: {int(escaped.sum())}/{len(states)} trials past the obstacles")
    depths = []
    for i in np.flatnonzero(escaped):
        q = states[i, -1, :nq]
        dist = float(task.goal_distance(jnp.asarray(states[i, -1])))
        at_limit = [
            j
            for j in range(nq)
            if min(q[j] - model.jnt_range[j, 0], model.jnt_range[j, 1] - q[j]) < 0.05
        ]
        solution, residual = inverse_kinematics(jnp.asarray(q))
        depth = deepest_contact(solution)
        depths.append(depth)
        print(
            f"trial {i:2d}: final distance {dist:.3f} m, joints at a limit "
            f"{at_limit}, max |dq| {np.abs(states[i, -1, nq:]).max():.2f} rad/s; "
            f"nearest IK solution: residual {float(residual):.1e} m, "
            f"deepest contact {depth:+.3f} m"
        )
    if depths:
        print(
            f"nearest IK solutions inside an obstacle: "
            f"{sum(d < -1e-3 for d in depths)}/{len(depths)}"
        )
    for base in (0.0, -0.3, -0.6):
        start = jnp.asarray(task.start_qpos).at[0].set(base)
        solution, residual = inverse_kinematics(start)
        print(
            f"from the start with q0 = {base:+.1f}: residual {float(residual):.1e} m, "
            f"deepest contact {deepest_contact(solution):+.3f} m, "
            f"q = {np.round(np.asarray(solution), 2).tolist()}"
        )


if __name__ == "__main__":
    main(*sys.argv[1:])
