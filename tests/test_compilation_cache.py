"""The persistent compilation cache (vimpc.compilation_cache, docs/speed.md)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from vimpc import compilation_cache

ROOT = Path(__file__).resolve().parents[1]


def test_cache_dir_from_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv(compilation_cache.ENV_VAR, raising=False)
    assert compilation_cache.cache_dir() == tmp_path / "vimpc" / "jax"
    for off in ("0", "off", "False", "no"):
        monkeypatch.setenv(compilation_cache.ENV_VAR, off)
        assert compilation_cache.cache_dir() is None
    monkeypatch.setenv(compilation_cache.ENV_VAR, str(tmp_path / "c"))
    assert compilation_cache.cache_dir() == tmp_path / "c"


def _bench(cache: Path) -> subprocess.CompletedProcess:
    # Without the suite's shared cache (tests/conftest.py): this one is the test's.
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env.update(
        {
            compilation_cache.ENV_VAR: str(cache),
            "PYTHONPATH": str(ROOT / "src"),
            "JAX_PLATFORMS": "cpu",
        }
    )
    argv = [sys.executable, "-m", "vimpc", "bench", "--only"]
    argv += ["svmpc_planar_nav_peer_setting", "--repeats", "5", "--json"]
    return subprocess.run(
        argv, env=env, capture_output=True, text=True, timeout=300, check=False
    )


def _entries(cache: Path) -> set[str]:
    return {p.name for p in cache.rglob("*") if p.is_file()}


@pytest.mark.slow
def test_second_invocation_compiles_nothing(tmp_path):
    # Every program the first run compiles is stored; the second run finds them
    # all, so it adds no entry (each cache miss writes one).
    cache = tmp_path / "cache"
    first = _bench(cache)
    assert first.returncode == 0, first.stderr
    after_first = _entries(cache)
    assert after_first, "the first run stored no program"
    second = _bench(cache)
    assert second.returncode == 0, second.stderr
    assert _entries(cache) == after_first


def test_off_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv(compilation_cache.ENV_VAR, "0")
    assert compilation_cache.cache_dir() is None
    # enable() with the cache off leaves JAX's setting alone and returns None.
    # The suite's own shared cache (tests/conftest.py) is set aside meanwhile.
    import jax

    suite_cache = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", None)
    try:
        assert compilation_cache.enable() is None
        assert not jax.config.jax_compilation_cache_dir
    finally:
        jax.config.update("jax_compilation_cache_dir", suite_cache)
