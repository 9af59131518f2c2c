"""Input normaliser: round trip, moments, constant features."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vimpc.models.normalizer import Normalizer


def test_round_trip_and_moments():
    data = 3.0 + 2.0 * jax.random.normal(jax.random.key(0), (500, 4))
    norm = Normalizer.fit(data)
    z = norm.normalize(data)
    np.testing.assert_allclose(z.mean(axis=0), 0.0, atol=1e-5)
    np.testing.assert_allclose(z.std(axis=0), 1.0, atol=1e-5)
    # float32 round trip: relative error of a few ulps of values ~ 3.
    np.testing.assert_allclose(norm.denormalize(z), data, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(
        norm.normalize(norm.denormalize(z[:3])), z[:3], atol=1e-5
    )


def test_constant_feature_gets_unit_scale():
    data = jnp.stack([jnp.full((10,), 2.0), jnp.arange(10.0)], axis=1)
    norm = Normalizer.fit(data)
    assert float(norm.std[0]) == 1.0
    assert bool(jnp.all(jnp.isfinite(norm.normalize(data))))


def test_identity_and_bad_input():
    ident = Normalizer.identity(3)
    x = jnp.arange(6.0).reshape(2, 3)
    np.testing.assert_array_equal(ident.normalize(x), x)
    with pytest.raises(ValueError, match="shape"):
        Normalizer.fit(jnp.zeros((0, 3)))
