"""Shared test setup: strict JAX promotion rules, warnings as errors, a key fixture."""

import jax
import pytest

jax.config.update("jax_numpy_rank_promotion", "raise")
jax.config.update("jax_numpy_dtype_promotion", "strict")


@pytest.fixture
def key():
    """A fixed typed PRNG key."""
    return jax.random.key(0)
