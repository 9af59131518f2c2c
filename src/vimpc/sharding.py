"""The sample axis of a sampling planner split across devices (docs/speed.md).

``sampling_planner(..., sample_sharding=sample_sharding())`` constrains the
``[N, H, nu]`` samples of every iteration to be split along N over a 1-D mesh of
devices; XLA then runs each device's rollouts where its samples are and reduces the
weights across devices. The result equals the unsharded planner's up to the order
of floating-point sums. On a CPU, ``XLA_FLAGS=--xla_force_host_platform_device_count=D``
(set before JAX starts) gives D host devices to try it.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
from jax.sharding import Mesh, NamedSharding, PartitionSpec

#: The mesh axis name of the sample axis.
AXIS = "samples"


def sample_sharding(
    devices: Sequence[jax.Device] | None = None, rank: int = 3
) -> NamedSharding:
    """A sharding that splits axis 0 of a rank-``rank`` array over ``devices``.

    Args:
        devices: the devices (None: all of ``jax.devices()``).
        rank: the rank of the sharded arrays (3 for ``[N, H, nu]`` samples).

    Returns:
        The :class:`jax.sharding.NamedSharding`.
    """
    devices = list(jax.devices() if devices is None else devices)
    if not devices:
        raise ValueError("sample_sharding needs at least one device")
    if rank < 1:
        raise ValueError(f"rank must be >= 1, got {rank}")
    mesh = Mesh(devices, (AXIS,))
    return NamedSharding(mesh, PartitionSpec(AXIS, *([None] * (rank - 1))))
