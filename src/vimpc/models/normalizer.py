"""Input normalisation of learned dynamics models.

A :class:`Normalizer` holds the per-feature mean and standard deviation of the model
inputs, fitted on the replay data before every training round, as in PETS (Chua et
al. 2018, https://arxiv.org/abs/1805.12114) and mbrl-lib's ``one_dim_tr_model.py``.
Features with (almost) zero spread get unit scale, so a constant input stays finite.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from vimpc.types import Array

#: Standard deviations below this are treated as a constant feature (scale 1).
STD_FLOOR = 1e-6


class Normalizer(eqx.Module):
    """Affine map ``x -> (x - mean) / std`` per feature.

    Attributes:
        mean: ``[D]`` float32 feature means.
        std: ``[D]`` float32 feature standard deviations (> 0).
    """

    mean: Array
    std: Array

    @staticmethod
    def identity(dim: int, dtype=jnp.float32) -> Normalizer:
        """The identity normaliser of ``dim`` features."""
        if dim < 1:
            raise ValueError(f"dim must be >= 1, got {dim}")
        return Normalizer(jnp.zeros((dim,), dtype), jnp.ones((dim,), dtype))

    @staticmethod
    def fit(data: Array) -> Normalizer:
        """Fit mean and std on ``data[B, D]`` (B >= 1)."""
        data = jnp.asarray(data)
        if data.ndim != 2 or data.shape[0] < 1:
            raise ValueError(
                f"data must have shape [B >= 1, D], got shape {tuple(data.shape)}"
            )
        mean = data.mean(axis=0)
        std = data.std(axis=0)
        std = jnp.where(std < STD_FLOOR, jnp.ones_like(std), std)
        return Normalizer(mean, std)

    def normalize(self, x: Array) -> Array:
        """``(x - mean) / std`` over the last axis."""
        shape = (1,) * (x.ndim - 1) + self.mean.shape
        return (x - self.mean.reshape(shape)) / self.std.reshape(shape)

    def denormalize(self, z: Array) -> Array:
        """``z * std + mean`` over the last axis (inverse of :meth:`normalize`)."""
        shape = (1,) * (z.ndim - 1) + self.mean.shape
        return z * self.std.reshape(shape) + self.mean.reshape(shape)
