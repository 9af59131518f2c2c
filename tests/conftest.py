"""Shared test setup: strict JAX promotion rules, warnings as errors, a key fixture.

The suite shares one persistent compilation cache in a temporary folder: the
test processes (pytest-xdist's workers, which inherit the controller's
environment) and the subprocesses the CLI tests start (which inherit theirs)
compile a program that another of them has compiled only once. The folder is
made when the first process loads this file and removed when the run ends; the
user's own cache is never touched.
"""

import os
import shutil
import tempfile

import jax
import pytest

_CACHE_ENV = "VIMPC_TEST_JAX_CACHE"
_OWNS_CACHE = _CACHE_ENV not in os.environ
if _OWNS_CACHE:
    os.environ[_CACHE_ENV] = tempfile.mkdtemp(prefix="vimpc-test-jax-cache-")
# JAX reads these at import in every subprocess; here it is imported already.
os.environ["JAX_COMPILATION_CACHE_DIR"] = os.environ[_CACHE_ENV]
os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "-1"
jax.config.update("jax_compilation_cache_dir", os.environ[_CACHE_ENV])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
# In-process CLI calls must not write to the user's compilation cache
# (tests/test_compilation_cache.py checks the cache in subprocesses of its own).
os.environ["VIMPC_COMPILATION_CACHE"] = "0"


def pytest_unconfigure(config):
    """The process that made the shared cache folder removes it."""
    if _OWNS_CACHE and not hasattr(config, "workerinput"):
        shutil.rmtree(os.environ[_CACHE_ENV], ignore_errors=True)
jax.config.update("jax_numpy_rank_promotion", "raise")
jax.config.update("jax_numpy_dtype_promotion", "strict")


@pytest.fixture
def key():
    """A fixed typed PRNG key."""
    return jax.random.key(0)
