"""Additive control noise around any batched model (stochastic dynamics).

Lambert et al., *Stein Variational Model Predictive Control*, CoRL 2020,
https://arxiv.org/abs/2011.07641, sec. 6 and app. K, table 2: the stochastic
HalfCheetah adds Gaussian noise to the control before the simulator applies it.
:class:`ControlNoise` does that in JAX, so that the wrapped model (a simulator behind
``jax.pure_callback`` or an analytic one) sees ``clip(u + sigma eps, -1, 1)``, on the
per-step path and on the whole-horizon one alike (the same noise from the same keys).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from vimpc import noise as base_noise
from vimpc.models.horizon import offers_simulate, simulate
from vimpc.types import CONTROL_HIGH, CONTROL_LOW, Array, Key, PyTree


def noisy_controls(key: Key, actions: Array, noise_std: float) -> Array:
    """``clip(actions + noise_std * eps, -1, 1)`` with ``eps ~ N(0, I)``.

    Args:
        key: the noise's randomness.
        actions: normalised controls of any shape.
        noise_std: sigma >= 0 in normalised units (0 returns the clipped actions).

    Returns:
        The noisy controls, same shape and dtype.
    """
    eps = base_noise.normal(key, actions.shape, actions.dtype, generator="threefry")
    return jnp.clip(actions + noise_std * eps, CONTROL_LOW, CONTROL_HIGH)


class ControlNoise(eqx.Module):
    """A model whose rows each get fresh Gaussian control noise at every step.

    Attributes:
        model: the wrapped batched model.
        noise_std: static sigma of the additive noise (normalised units).
    """

    model: eqx.Module
    noise_std: float = eqx.field(static=True)

    def __check_init__(self):
        if not self.noise_std >= 0:
            raise ValueError(f"noise_std must be >= 0, got {self.noise_std}")

    def init_rollout(self, key: Key, num_rows: int) -> PyTree:
        """The wrapped model's rollout state."""
        return self.model.init_rollout(key, num_rows)

    def init_step(self, key: Key, num_rows: int) -> PyTree:
        """The wrapped model's per-row state."""
        return self.model.init_step(key, num_rows)

    def step(
        self, key: Key, rollout_state: PyTree, states: Array, actions: Array
    ) -> Array:
        """Next states ``[R, nx]`` under ``clip(actions + noise_std * eps)``."""
        key_noise, key_model = jax.random.split(key)
        noisy = noisy_controls(key_noise, actions, self.noise_std)
        return self.model.step(key_model, rollout_state, states, noisy)

    @property
    def simulate(self):
        """The whole-horizon hook where the wrapped model has one, else None.

        See :mod:`vimpc.models.horizon`; the noise is the per-step path's.
        """
        return self._simulate if offers_simulate(self.model) else None

    def _simulate(
        self, keys: Array, rollout_state: PyTree, states: Array, actions: Array
    ) -> Array:
        # Step t's key splits as in step(): the same noise on both paths, drawn
        # per step with that step's [R, nu] shape.
        pairs = jax.vmap(jax.random.split)(keys)  # [H, 2]
        noisy = jax.vmap(noisy_controls, in_axes=(0, 1, None), out_axes=1)(
            pairs[:, 0], actions, self.noise_std
        )
        return simulate(self.model, pairs[:, 1], rollout_state, states, noisy)
