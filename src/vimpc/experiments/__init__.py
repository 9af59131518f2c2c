"""Experiments: paper reproductions, speed benchmarks and sweeps (may use jax.jit)."""
