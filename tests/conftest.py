"""Shared test setup: strict JAX promotion rules, warnings as errors, a key fixture.

The suite shares one persistent compilation cache in a temporary folder: the
test processes (pytest-xdist's workers, which inherit the controller's
environment) and the subprocesses the CLI tests start (which inherit theirs)
compile a program that another of them has compiled only once. The folder is
made when the first process loads this file and removed when the run ends; the
user's own vimpc cache is never touched.
"""

import os
import shutil
import tempfile

import jax
import pytest

from vimpc import compilation_cache

# A cache folder set before the run (``make mutate`` sets its own) is used as it is.
_OWNS_CACHE = "JAX_COMPILATION_CACHE_DIR" not in os.environ
if _OWNS_CACHE:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(
        prefix="vimpc-test-jax-cache-"
    )
# The subprocesses' JAX reads these at import; this process's JAX is imported already,
# so the folder is set the way the vimpc command sets its own (every program cached).
os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "-1"
compilation_cache.enable(os.environ["JAX_COMPILATION_CACHE_DIR"])
# In-process CLI calls must not write to the user's compilation cache
# (tests/test_compilation_cache.py checks the cache in subprocesses of its own).
os.environ["VIMPC_COMPILATION_CACHE"] = "0"
jax.config.update("jax_numpy_rank_promotion", "raise")
jax.config.update("jax_numpy_dtype_promotion", "strict")


def pytest_unconfigure(config):
    """The process that made the shared cache folder removes it."""
    if _OWNS_CACHE:  # the workers inherit the folder: only the controller owns it
        shutil.rmtree(os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)


@pytest.fixture
def key():
    """A fixed typed PRNG key."""
    return jax.random.key(0)
