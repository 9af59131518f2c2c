"""Where an ensemble step's time goes, against the float32 matmul rate (docs/speed.md).

In one process, at the ``pets_cem_k500_p20_h30`` size (10 000 rows, 5 members of
24 -> 200 x 4 -> 36): the matmul rate of a large square product and of the
[2000, 200] x [200, 200] blocks themselves; one ensemble forward pass laid out as a
batched (vmapped) product and as one 2-D product per member; and one TS1 step with
its pieces (the permutation as planned and :func:`jax.random.permutation`,
noise). Prints JSON lines with the load average.

    PYTHONPATH=src python benchmarks/ensemble_speed.py
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from vimpc import noise
from vimpc.experiments.bench_pets import flop_per_row_step
from vimpc.models.ensemble import ensemble


def time_fn(fn, *args, repeats: int) -> float:
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
    return float(np.median(times)) * 1e3


def emit(**rec) -> None:
    rec["load_1m"] = os.getloadavg()[0]
    print(json.dumps(rec), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=10000)
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    key = jax.random.key(0)
    a = jax.random.normal(key, (2048, 2048), jnp.float32)
    ms = time_fn(jax.jit(lambda x: x @ x), a, repeats=args.repeats)
    emit(what="sgemm 2048^3", ms=ms, gflops=2 * 2048**3 / ms / 1e6)
    rows, members = args.rows, 5
    block = rows // members
    x = jax.random.normal(key, (block, 200), jnp.float32)
    w = jax.random.normal(key, (200, 200), jnp.float32)
    ms = time_fn(jax.jit(lambda x, w: x @ w), x, w, repeats=args.repeats)
    emit(
        what=f"sgemm [{block},200]x[200,200]",
        ms=ms,
        gflops=2 * block * 200 * 200 / ms / 1e6,
    )

    model = ensemble(
        key=key,
        state_dim=18,
        action_dim=6,
        num_members=members,
        hidden=(200, 200, 200, 200),
        propagation="ts1",
    )
    inputs = jax.random.normal(key, (members, block, 24), jnp.float32)
    flop = flop_per_row_step() * rows

    vmapped = jax.jit(lambda m, xi: m.predict_members(xi))

    def per_member(m, xi):
        outs = []
        for e in range(members):
            h = xi[e]
            last = len(m.members.weights) - 1
            for i, (wt, b) in enumerate(
                zip(m.members.weights, m.members.biases, strict=True)
            ):
                h = h @ wt[e] + b[e][None]
                if i < last:
                    h = jax.nn.silu(h)
            outs.append(h)
        return jnp.stack(outs)

    for label, fn in (
        ("forward vmapped", vmapped),
        ("forward per-member 2-D", jax.jit(per_member)),
    ):
        ms = time_fn(fn, model, inputs, repeats=args.repeats)
        emit(what=label, ms=ms, gflops=flop / ms / 1e6)

    states = jax.random.normal(key, (rows, 18), jnp.float32)
    actions = jnp.zeros((rows, 6), jnp.float32)
    for gen in noise.GENERATORS:
        with noise.use_generator(gen):
            step = jax.jit(lambda k, s, u: model.step(k, None, s, u))
            ms = time_fn(step, key, states, actions, repeats=args.repeats)
        emit(what="ts1 step", generator=gen, ms=ms, gflops=flop / ms / 1e6)
    for label, fn in (
        ("permutation (noise.permutation, as planned)", noise.permutation),
        ("permutation (jax.random.permutation)", jax.random.permutation),
    ):
        perm = jax.jit(lambda k, fn=fn: fn(k, rows))
        emit(what=label, ms=time_fn(perm, key, repeats=args.repeats))
    for gen in noise.GENERATORS:
        fn = jax.jit(
            lambda k, g=gen: noise.normal(k, (members, block, 18), generator=g)
        )
        emit(
            what="step noise", generator=gen, ms=time_fn(fn, key, repeats=args.repeats)
        )


if __name__ == "__main__":
    main()
