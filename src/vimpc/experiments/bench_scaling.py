"""``vimpc bench --scaling``: time per MPC step against N and H (docs/speed.md).

MPPI on the ``mppi_pointmass_*`` double integrator and PETS on the
``pets_cem_*`` ensemble (5 particles), each swept over the number of samples N at
horizon 30 and over the horizon H at a fixed N. Each point is one
:func:`vimpc.experiments.bench.time_case` record; the figure has time per step on
log-log axes, one panel per sweep.
"""

from __future__ import annotations

from typing import Any

from vimpc.experiments.bench import time_case
from vimpc.experiments.bench_cases import _mppi_case
from vimpc.experiments.bench_pets import _case as _pets_case

#: (planner, swept, values, fixed N, fixed H): the full sweeps.
SWEEPS: tuple[tuple[str, str, tuple[int, ...], int, int], ...] = (
    ("mppi", "N", (100, 300, 1000, 3000, 10000, 16000), 1000, 30),
    ("mppi", "H", (10, 30, 100, 200), 1000, 30),
    ("pets", "N", (100, 300, 1000, 3000), 100, 30),
    ("pets", "H", (10, 30, 100, 200), 100, 30),
)
#: --quick: fewer points and a PETS N sweep that stays under a second per step on a CPU.
QUICK_SWEEPS: tuple[tuple[str, str, tuple[int, ...], int, int], ...] = (
    ("mppi", "N", (100, 1000, 10000), 1000, 30),
    ("mppi", "H", (10, 30, 100), 1000, 30),
    ("pets", "N", (100, 300), 100, 30),
    ("pets", "H", (10, 30), 100, 30),
)
PETS_PARTICLES = 5


def _case(planner: str, num_samples: int, horizon: int):
    if planner == "mppi":
        return _mppi_case(num_samples, horizon, quality_check=False)
    return _pets_case(num_samples, PETS_PARTICLES, planner="pets", horizon=horizon)


def run(*, quick: bool = False, repeats: int = 5, seed: int = 0, on_point=None):
    """The scaling records, one per point, in sweep order.

    Args:
        quick: the reduced sweeps.
        repeats: timed steps per point (at least 5).
        seed: PRNG seed.
        on_point: called with each record as it is made (progress, JSON lines).

    Returns:
        The list of records (``planner``, ``swept``, ``N``, ``H``, ``median_ms``...).
    """
    records: list[dict[str, Any]] = []
    for planner, swept, values, fixed_n, fixed_h in QUICK_SWEEPS if quick else SWEEPS:
        for value in values:
            n, h = (value, fixed_h) if swept == "N" else (fixed_n, value)
            record = time_case(_case(planner, n, h), repeats=repeats, seed=seed)
            record.pop("times_ms", None)
            record.update({"name": f"scaling_{planner}_{swept}", "swept": swept})
            records.append(record)
            if on_point is not None:
                on_point(record)
    return records
