"""Pendulum swing-up: gymnasium Pendulum-v1 physics (g 10, m 1, l 1, dt 0.05) in JAX.

x = (theta, theta_dot), theta = 0 upright, starting hanging down at rest; u = torque in
[-2, 2] N m. Success: |theta| < 0.3 rad (wrapped) in each of the last 10 states.
"""

import jax.numpy as jnp

from vimpc.tasks import task_from_functions


def dynamics(x, u):  # 3 g / (2 l) = 15, 3 / (m l^2) = 3; |theta_dot| <= 8
    theta_dot = jnp.clip(x[1] + (15.0 * jnp.sin(x[0]) + 3.0 * u[0]) * 0.05, -8.0, 8.0)
    return jnp.stack([x[0] + theta_dot * 0.05, theta_dot])


def cost(x, u, x_next):  # gymnasium's cost, of the state before the step
    theta = jnp.arctan2(jnp.sin(x[0]), jnp.cos(x[0]))  # wrapped to (-pi, pi]
    return theta**2 + 0.1 * x[1] ** 2 + 0.001 * u[0] ** 2


# fmt: off
pendulum = task_from_functions("pendulum", dynamics, cost, initial_state=[jnp.pi, 0.0],
    action_low=[-2.0], action_high=[2.0], horizon=50, episode_length=200, dt=0.05,
    success=lambda xs: jnp.all(jnp.cos(xs[-10:, 0]) > jnp.cos(0.3)))
