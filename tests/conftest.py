"""Shared test setup: strict JAX promotion rules, warnings as errors, a key fixture."""

import os

import jax
import pytest

# In-process CLI calls must not write to the user's compilation cache
# (tests/test_compilation_cache.py checks the cache in subprocesses of its own).
os.environ["VIMPC_COMPILATION_CACHE"] = "0"
jax.config.update("jax_numpy_rank_promotion", "raise")
jax.config.update("jax_numpy_dtype_promotion", "strict")


@pytest.fixture
def key():
    """A fixed typed PRNG key."""
    return jax.random.key(0)
