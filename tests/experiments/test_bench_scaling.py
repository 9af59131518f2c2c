"""``vimpc bench --scaling``: its sweeps and its figure (timing is not tested)."""

from vimpc.experiments import bench_scaling
from vimpc.plotting import scaling as scaling_module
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
    # With peer points (benchmarks/peers/scaling.py): one dashed line per peer and
    # planner in each panel, beside vimpc's solid ones.
    import matplotlib.pyplot as plt

    peers = [
        dict(r, label=f"peer of {r['planner']}", median_ms=2 * r["median_ms"])
        for r in records
    ]
    drawn = []
    real_save = scaling_module.save
    scaling_module.save = lambda fig, where: drawn.append(fig) or real_save(fig, where)
    try:
        path = scaling_figure(records, tmp_path / "with_peers.png", peers=peers)
    finally:
        scaling_module.save = real_save
    assert path.exists()
    for ax in drawn[0].axes:
        styles = sorted(line.get_linestyle() for line in ax.get_lines())
        assert styles == ["-", "-", "--", "--"]
    plt.close("all")


def test_cli_scaling_writes_json_and_figure(tmp_path, monkeypatch, capsys):
    import json

    from vimpc.cli import main

    # Three tiny MPPI points: the command's glue, not its timings.
    tiny = (("mppi", "N", (8, 16), 8, 4), ("mppi", "H", (4,), 8, 4))
    monkeypatch.setattr(bench_scaling, "QUICK_SWEEPS", tiny)
    out = tmp_path / "scaling"
    code = main(
        [
            "bench",
            "--scaling",
            "--quick",
            "--repeats",
            "5",
            "--json",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    lines = capsys.readouterr().out.splitlines()
    assert [json.loads(line)["N"] for line in lines] == [8, 16, 8]
    records = json.loads((out / "scaling.json").read_text())["records"]
    assert [(r["swept"], r["H"]) for r in records] == [("N", 4), ("N", 4), ("H", 4)]
    assert (out / "scaling.png").stat().st_size > 1000
