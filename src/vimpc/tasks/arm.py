"""The 7-DOF reaching task of Lambert et al. 2020, fig. 3 and app. K (``arm7_reach``).

Lambert et al., *Stein Variational Model Predictive Control*, CoRL 2020,
https://arxiv.org/abs/2011.07641, sec. 6 ("Manipulation"), app. K, eq. (94)-(95),
tables 2-3.

A Panda-like arm (``assets/arm7.xml``: the Franka Emika Panda's published
kinematics and joint limits, this project's own shapes) moves under joint-velocity
control, ``u = dq/dt`` in [-1, 1] rad/s, held for dt = 0.067 s per step, 150 steps.
The state is ``x = (q, dq/dt)`` in R^14; the costs are those of eq. (94)-(95) on
the end-effector position ``e`` and velocity ``de/dt``:

* ``c = ||e - g||^2 + 0.25 ||de/dt||^2 + 0.1 ||u||^2`` (eq. 94),
* ``c_T = 5000 ||e - g||^2 + 0.1 ||de/dt||^2`` (eq. 95),

with ``e`` read from the next state. Obstacles (two boxes that the arm's links collide
with) sit between the start and the goal so that the greedy direction, straight
at the goal, runs into the opening between them, which is too narrow for the hand:
the local-minimum trap of fig. 3. The cost knows nothing of the obstacles; the
simulator stops the arm there. An episode succeeds when the end effector ends within
``goal_radius`` of the goal.

The end-effector position is a JAX function of ``q`` (forward kinematics along the
model's chain of hinge joints, read from the compiled model), its velocity the
Jacobian-vector product ``J(q) dq/dt``; the dynamics run in MuJoCo
(:class:`vimpc.models.mujoco.MjcfModel`).
"""

from __future__ import annotations

import dataclasses
import functools
import pathlib
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from vimpc.tasks.base import Task
from vimpc.types import CONTROL_HIGH, CONTROL_LOW, Array, Key

#: The arm shipped with the package.
ARM7_XML = pathlib.Path(__file__).with_name("assets") / "arm7.xml"
#: The site whose position is the end effector ``e``.
END_EFFECTOR_SITE = "end_effector"


class Chain(NamedTuple):
    """The kinematic chain from the world to the end-effector site (NumPy constants).

    Attributes:
        body_pos: ``[J, 3]`` each joint body's offset in its parent's frame.
        body_rot: ``[J, 3, 3]`` its rotation in its parent's frame.
        joint_pos: ``[J, 3]`` the hinge's anchor in the body frame.
        joint_axis: ``[J, 3]`` the hinge's unit axis in the body frame.
        site_pos: ``[3]`` the end-effector site in the last body's frame.
        ctrl_low: ``[nu]`` lower ends of the actuators' control ranges.
        ctrl_high: ``[nu]`` upper ends.
    """

    body_pos: np.ndarray
    body_rot: np.ndarray
    joint_pos: np.ndarray
    joint_axis: np.ndarray
    site_pos: np.ndarray
    ctrl_low: np.ndarray
    ctrl_high: np.ndarray


def _quat_to_mat(quat: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(quat, np.float64) / np.linalg.norm(quat)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


@functools.lru_cache(maxsize=8)
def arm_chain(path: str, num_joints: int) -> Chain:
    """Read the serial hinge chain of the arm in ``path`` (checked, cached).

    The chain runs from the world body to the body of the site ``end_effector``;
    every body on it carries exactly one hinge joint, in ``qpos`` order, with one
    actuator per joint in the same order.

    Args:
        path: the MJCF file.
        num_joints: the joints (and actuators) the task plans for.

    Returns:
        The chain's constants.

    Raises:
        ValueError: a missing or unloadable file, or a model that is not such a
            chain of ``num_joints`` joints with as many actuators (one line naming
            the file and what differs).
    """
    from vimpc.models.mujoco import load_mjcf

    # First: a missing file or mujoco package is reported by load_mjcf.
    model = load_mjcf(path)
    import mujoco

    where = f"MuJoCo model file {path!r}"
    if model.nu != num_joints:
        raise ValueError(
            f"{where} has {model.nu} actuators; the planner controls {num_joints} "
            "joint velocities"
        )
    if model.nq != num_joints or model.nv != num_joints:
        raise ValueError(
            f"{where} has nq={model.nq}, nv={model.nv}; the task needs {num_joints} "
            "hinge joints"
        )
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, END_EFFECTOR_SITE)
    if site < 0:
        raise ValueError(f"{where} has no site {END_EFFECTOR_SITE!r}")
    bodies = []
    body = int(model.site_bodyid[site])
    while body != 0:
        bodies.append(body)
        body = int(model.body_parentid[body])
    bodies.reverse()
    joints = []
    for body in bodies:
        count, first = int(model.body_jntnum[body]), int(model.body_jntadr[body])
        if count != 1 or model.jnt_type[first] != mujoco.mjtJoint.mjJNT_HINGE:
            raise ValueError(
                f"{where}: body {model.body(body).name!r} on the end effector's chain "
                "must carry exactly one hinge joint"
            )
        joints.append(first)
    if joints != list(range(num_joints)):
        raise ValueError(
            f"{where}: the end effector's chain has joints {joints}, expected the "
            f"{num_joints} joints of the model in order"
        )
    driven = [int(j) for j in model.actuator_trnid[:, 0]]
    if driven != joints:
        raise ValueError(
            f"{where}: actuators drive joints {driven}, expected one per joint in "
            f"order {joints}"
        )
    return Chain(
        body_pos=np.asarray(model.body_pos[bodies], np.float64),
        body_rot=np.stack([_quat_to_mat(model.body_quat[b]) for b in bodies]),
        joint_pos=np.asarray(model.jnt_pos[joints], np.float64),
        joint_axis=np.asarray(model.jnt_axis[joints], np.float64),
        site_pos=np.asarray(model.site_pos[site], np.float64),
        ctrl_low=np.asarray(model.actuator_ctrlrange[:, 0], np.float64),
        ctrl_high=np.asarray(model.actuator_ctrlrange[:, 1], np.float64),
    )


def _axis_angle(axis: Array, angle: Array) -> Array:
    # Rodrigues' formula, R = I + sin(a) K + (1 - cos(a)) K^2.
    x, y, z = axis[0], axis[1], axis[2]
    zero = jnp.zeros_like(x)
    skew = jnp.stack(
        [jnp.stack([zero, -z, y]), jnp.stack([z, zero, -x]), jnp.stack([-y, x, zero])]
    )
    eye = jnp.eye(3, dtype=angle.dtype)
    return eye + jnp.sin(angle) * skew + (1.0 - jnp.cos(angle)) * (skew @ skew)


def forward_kinematics(chain: Chain, q: Array) -> Array:
    """End-effector position ``e[3]`` (world frame) of the joint angles ``q[J]``.

    Each body frame is its parent's composed with the body's fixed offset and then
    the hinge's rotation about its axis through its anchor, as MuJoCo composes them.

    Args:
        chain: from :func:`arm_chain`.
        q: ``[J]`` joint angles (rad).

    Returns:
        ``[3]`` the site's position, in q's dtype.
    """
    dtype = q.dtype
    rot = jnp.eye(3, dtype=dtype)
    pos = jnp.zeros(3, dtype)
    for j in range(chain.body_pos.shape[0]):
        body_pos = jnp.asarray(chain.body_pos[j], dtype)
        anchor = jnp.asarray(chain.joint_pos[j], dtype)
        axis = jnp.asarray(chain.joint_axis[j], dtype)
        pos = pos + rot @ body_pos
        rot = rot @ jnp.asarray(chain.body_rot[j], dtype)
        hinge = _axis_angle(axis, q[j])
        pos = pos + rot @ (anchor - hinge @ anchor)
        rot = rot @ hinge
    return pos + rot @ jnp.asarray(chain.site_pos, dtype)


@dataclasses.dataclass(frozen=True)
class Arm7Reach(Task):
    """Reach a goal with a 7-DOF arm around an obstacle trap (fig. 3, eq. 94-95).

    Attributes:
        model_file: the MJCF file of the arm and its obstacles ("" for the one
            shipped with the package, ``assets/arm7.xml``).
        frame_skip: physics steps per control period (dt = timestep x frame_skip,
            0.067 s for the shipped model).
        goal: ``(x, y, z)`` the end-effector goal in metres.
        start_qpos: the start configuration (rad), at rest.
        goal_radius: success: the final end-effector distance to the goal (m) is
            at most this (the paper reports terminal costs only; the trap holds
            the hand at least 0.33 m away).
        wall_y: the plane ``y = wall_y`` through the obstacles, between the start
            (y = +0.3) and the goal (y = -0.3) of the shipped model: a final end
            effector on the goal's side of it has got past the trap
            (:meth:`past_obstacles`).
        w_pos: weight of ``||e - g||^2`` in eq. (94).
        w_vel: weight of ``||de/dt||^2`` in eq. (94).
        w_ctrl: weight of ``||u||^2`` in eq. (94), ``u`` in rad/s.
        w_terminal_pos: weight of ``||e - g||^2`` in eq. (95).
        w_terminal_vel: weight of ``||de/dt||^2`` in eq. (95).
        backend: the simulator of the planner's model, ``"native"``
            (``mujoco.rollout`` on the host) or ``"mjx"`` (MuJoCo's JAX backend,
            the package ``mujoco-mjx``); the true environment is always native.
    """

    name: ClassVar[str] = "arm7_reach"
    state_dim: ClassVar[int] = 14
    action_dim: ClassVar[int] = 7
    is_jax: ClassVar[bool] = False
    #: ``vimpc run`` plans with the simulator itself (``oracle_model``).
    oracle_planning: ClassVar[bool] = True
    episode_length: int = 150
    horizon: int = 64
    model_file: str = ""
    frame_skip: int = 2
    goal: tuple[float, float, float] = (0.6, -0.3, 0.15)
    start_qpos: tuple[float, ...] = (
        0.2637,
        0.6041,
        0.2271,
        -1.7219,
        -0.1733,
        2.3064,
        0.8279,
    )
    goal_radius: float = 0.1
    wall_y: float = 0.0
    w_pos: float = 1.0
    w_vel: float = 0.25
    w_ctrl: float = 0.1
    w_terminal_pos: float = 5000.0
    w_terminal_vel: float = 0.1
    backend: str = "native"

    def __post_init__(self):
        if len(self.goal) != 3:
            raise ValueError(f"goal must be (x, y, z), got {self.goal!r}")
        if len(self.start_qpos) != self.action_dim:
            raise ValueError(
                f"start_qpos must have {self.action_dim} joint angles, got "
                f"{len(self.start_qpos)}"
            )
        if self.frame_skip < 1:
            raise ValueError(f"frame_skip must be >= 1, got {self.frame_skip}")
        from vimpc.models.mujoco import BACKENDS

        if self.backend not in BACKENDS:
            raise ValueError(
                f"backend must be one of {', '.join(BACKENDS)}, got {self.backend!r}"
            )
        # Loads and checks the model now, so that a bad file fails at make_task.
        self.chain  # noqa: B018

    @property
    def model_path(self) -> str:
        """The MJCF file in use."""
        return str(ARM7_XML) if not self.model_file else self.model_file

    @property
    def chain(self) -> Chain:
        """The arm's kinematic chain (:func:`arm_chain`)."""
        return arm_chain(self.model_path, self.action_dim)

    @property
    def dt(self) -> float:
        """Control period in seconds (the model's timestep times ``frame_skip``)."""
        from vimpc.models.mujoco import load_mjcf

        return float(load_mjcf(self.model_path).opt.timestep) * self.frame_skip

    def end_effector(self, state: Array) -> tuple[Array, Array]:
        """``(e[3], de/dt[3])`` of one state ``(q, dq/dt)``: FK and ``J(q) dq/dt``."""
        nq = self.action_dim
        fk = functools.partial(forward_kinematics, self.chain)
        return jax.jvp(fk, (state[:nq],), (state[nq:],))

    def goal_distance(self, states: Array) -> Array:
        """End-effector distance to the goal of ``states[..., nx]`` (metres)."""
        fk = functools.partial(forward_kinematics, self.chain)
        flat = states.reshape((-1, states.shape[-1]))[:, : self.action_dim]
        e = jax.vmap(fk)(flat)
        dist = jnp.linalg.norm(e - jnp.asarray(self.goal, e.dtype)[None], axis=-1)
        return dist.reshape(states.shape[:-1])

    def joint_velocity(self, action: Array) -> Array:
        """The commanded joint velocities (rad/s) of a normalised action."""
        low = jnp.asarray(self.chain.ctrl_low, action.dtype)
        high = jnp.asarray(self.chain.ctrl_high, action.dtype)
        fraction = 0.5 * (jnp.clip(action, CONTROL_LOW, CONTROL_HIGH) + 1.0)
        return low * (1.0 - fraction) + high * fraction

    def cost(self, state: Array, action: Array, next_state: Array) -> Array:
        """Eq. (94) at the next state: distance, end-effector speed, control."""
        del state
        e, e_dot = self.end_effector(next_state)
        error = e - jnp.asarray(self.goal, e.dtype)
        u = self.joint_velocity(action)
        return (
            self.w_pos * jnp.sum(error**2)
            + self.w_vel * jnp.sum(e_dot**2)
            + self.w_ctrl * jnp.sum(u**2)
        )

    def terminal_cost(self, state: Array) -> Array:
        """Eq. (95): ``5000 ||e - g||^2 + 0.1 ||de/dt||^2``."""
        e, e_dot = self.end_effector(state)
        error = e - jnp.asarray(self.goal, e.dtype)
        return self.w_terminal_pos * jnp.sum(error**2) + self.w_terminal_vel * jnp.sum(
            e_dot**2
        )

    def success(self, states: Array) -> Array:
        """The final end effector within ``goal_radius`` of the goal."""
        return self.goal_distance(states[-1]) <= self.goal_radius

    def past_obstacles(self, states: Array) -> Array:
        """The final end effector on the goal's side of the plane ``y = wall_y``.

        Out of the trap whatever its distance to the goal (docs/mujoco.md shows
        where the trapped and the escaped trials end).
        """
        nq = self.action_dim
        e = forward_kinematics(self.chain, states[-1, :nq])
        goal_side = jnp.sign(jnp.asarray(self.goal[1], e.dtype) - self.wall_y)
        return jnp.sign(e[1] - self.wall_y) == goal_side

    def initial_state(self, key: Key) -> Array:
        """``(start_qpos, 0)``, float32 (deterministic)."""
        del key
        qpos = jnp.asarray(self.start_qpos, jnp.float32)
        return jnp.concatenate([qpos, jnp.zeros_like(qpos)])

    def dynamics(self, key: Key, state: Array, action: Array) -> Array:
        """Not a JAX task: the true dynamics run in MuJoCo."""
        raise ValueError(
            f"task {self.name!r} runs in MuJoCo; use make_env() or oracle_model()"
        )

    def obstacle_footprints(self) -> list[np.ndarray]:
        """Top-view outlines ``[4, 2]`` (x, y corners) of the model's obstacle boxes.

        The obstacles are the box geoms whose names begin with ``obstacle``.
        """
        import mujoco

        from vimpc.models.mujoco import load_mjcf

        model = load_mjcf(self.model_path)
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        outlines = []
        for index in range(model.ngeom):
            name = model.geom(index).name
            if not name.startswith("obstacle"):
                continue
            if model.geom_type[index] != mujoco.mjtGeom.mjGEOM_BOX:
                continue
            half = model.geom_size[index][:2]
            rot = data.geom_xmat[index].reshape(3, 3)[:2, :2]
            corners = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * half
            outlines.append(data.geom_xpos[index][:2] + corners @ rot.T)
        return outlines

    def make_env(self):
        """The host environment (:class:`vimpc.models.mujoco.MjcfEnv`)."""
        from vimpc.models.mujoco import MjcfEnv

        return MjcfEnv(
            self.model_path, frame_skip=self.frame_skip, initial_qpos=self.start_qpos
        )

    def oracle_model(self):
        """The simulator as a batched model on ``backend``.

        ``"native"``: ``mujoco.rollout`` on the host; ``"mjx"``: MJX in JAX.
        """
        from vimpc.models.mujoco import mjcf_model

        return mjcf_model(self.model_path, self.frame_skip, self.backend)
