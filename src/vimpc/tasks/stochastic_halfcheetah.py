"""The stochastic HalfCheetah of Lambert et al. 2020, fig. 4 and app. K.

Lambert et al., *Stein Variational Model Predictive Control*, CoRL 2020,
https://arxiv.org/abs/2011.07641, sec. 6 ("Stochastic Half-Cheetah"), app. K,
eq. (96), tables 2-3.

Gymnasium's HalfCheetah-v5 with its own torque range [-1, 1] (table 2's control
limits), dt = 0.05 s (5 physics steps of 0.01 s), 300 steps, and additive Gaussian
noise in the control space, ``u + eps`` with ``eps ~ N(0, 0.25 I)`` (table 2's
sigma^2_dyn), drawn afresh at every step of the true environment and of the oracle
model's rollouts (clipped to [-1, 1] as MuJoCo clips the control). The cost is
eq. (96), ``0.1 ||u||^2 - v (1 + sgn(cos beta)) / 2``: forward velocity counts only
while the body faces forward (Okada & Taniguchi's HalfCheetah reward, which
``halfcheetah`` already computes, with the torque range of eq. 96's ``u``). ``u`` is
the planned control, before the noise.

The state leaves out the root x as :mod:`vimpc.tasks.locomotion` does (R^17 where
table 2 lists R^18).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from vimpc.tasks.locomotion import HalfCheetah
from vimpc.types import Key


class NoisyControlEnv:
    """A host environment whose applied control is ``clip(u + noise_std * eps)``.

    Args:
        env: ``reset(key)`` and ``step(key, action)`` on NumPy arrays.
        noise_std: sigma of the additive control noise (normalised units).
    """

    def __init__(self, env, noise_std: float):
        self.env = env
        self.noise_std = float(noise_std)

    def __getattr__(self, name):
        # model, data and the rest of the wrapped env (rendering reads them).
        if name == "env":
            raise AttributeError(name)
        return getattr(self.env, name)

    def reset(self, key: Key) -> np.ndarray:
        """The wrapped env's reset."""
        return self.env.reset(key)

    def step(self, key: Key, action: np.ndarray) -> np.ndarray:
        """One step of the wrapped env under the noisy control (noise from ``key``)."""
        import jax

        from vimpc.models.noise import noisy_controls

        key_noise, key_env = jax.random.split(key)
        noisy = noisy_controls(
            key_noise, jax.numpy.asarray(action, jax.numpy.float32), self.noise_std
        )
        return self.env.step(key_env, np.asarray(noisy, np.float32))


@dataclasses.dataclass(frozen=True)
class StochasticHalfCheetah(HalfCheetah):
    """HalfCheetah with control noise sigma^2 = 0.25 and the cost of eq. (96).

    Attributes:
        control_noise_std: sigma of the additive control noise (table 2:
            sigma^2 = 0.25, so 0.5) in the true env and the oracle model.
    """

    name: ClassVar[str] = "stochastic_halfcheetah"
    #: ``vimpc run`` plans with the simulator itself (``oracle_model``).
    oracle_planning: ClassVar[bool] = True
    episode_length: int = 300
    horizon: int = 30
    action_scale: float = 1.0
    control_noise_std: float = 0.5

    def __post_init__(self):
        if not self.control_noise_std >= 0:
            raise ValueError(
                f"control_noise_std must be >= 0, got {self.control_noise_std}"
            )

    def make_env(self):
        """The gymnasium MuJoCo env behind :class:`NoisyControlEnv`."""
        return NoisyControlEnv(super().make_env(), self.control_noise_std)

    def oracle_model(self):
        """The simulator with the same control noise (:class:`ControlNoise`)."""
        from vimpc.models.noise import ControlNoise

        return ControlNoise(super().oracle_model(), self.control_noise_std)
