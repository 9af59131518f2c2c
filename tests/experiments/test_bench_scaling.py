"""``vimpc bench --scaling``: its sweeps and its figure (timing is not tested)."""

from vimpc.experiments import bench_scaling
from vimpc.plotting.scaling import scaling_figure


def test_sweeps_cover_the_documented_ranges():
    by = {(p, s): v for p, s, v, _, _ in bench_scaling.SWEEPS}
    assert min(by["mppi", "N"]) == 100 and max(by["mppi", "N"]) >= 16000
    assert min(by["mppi", "H"]) == 10 and max(by["mppi", "H"]) == 200
    assert max(by["pets", "H"]) == 200
    for sweeps in (bench_scaling.SWEEPS, bench_scaling.QUICK_SWEEPS):
        for _, _, values, _, _ in sweeps:
            assert list(values) == sorted(set(values))


def test_figure_from_records(tmp_path):
    records = [
        {
            "planner": p,
            "swept": s,
            "N": n,
            "H": h,
            "median_ms": 0.01 * n * h,
            "device": "cpu",
            "jax_version": "x",
        }
        for p in ("mppi", "pets")
        for s, n, h in (("N", 100, 30), ("N", 1000, 30), ("H", 100, 10), ("H", 100, 30))
    ]
    path = scaling_figure(records, tmp_path / "scaling.png")
    assert path.exists() and path.stat().st_size > 1000
