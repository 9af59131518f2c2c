"""The smcp-toy reproduction (Piché et al. 2019, fig. 4.1): route masses, figure."""

import numpy as np
import pytest

from vimpc.experiments import reproduce, smcp_toy
from vimpc.tasks import make_task


def _path(points, steps=20):
    points = np.asarray(points, np.float64)
    out = [points[0]]
    for a, b in zip(points[:-1], points[1:], strict=True):
        for t in np.linspace(0.0, 1.0, steps)[1:]:
            out.append((1 - t) * a + t * b)
    xy = np.asarray(out)
    return np.concatenate([xy, np.zeros((len(xy), 1))], axis=1)  # (x, y, collided)


def test_side_masses_classify_above_below_and_short_paths():
    task = make_task("pointmass_wall")
    above = _path([(0.0, 0.5), (0.5, 0.9), (1.0, 0.5)])
    below = _path([(0.0, 0.5), (0.5, 0.1), (1.0, 0.5)])
    short = _path([(0.0, 0.5), (0.4, 0.55), (0.45, 0.6)])  # never passes the wall
    states = np.stack([above, below, short])
    masses = smcp_toy.side_masses(task, states, np.array([0.5, 0.3, 0.2]))
    assert masses["mass_above"] == pytest.approx(0.5)
    assert masses["mass_below"] == pytest.approx(0.3)
    assert masses["mass_past"] == pytest.approx(0.8)
    # Weights are normalised; all-zero weights count as uniform.
    masses = smcp_toy.side_masses(task, states, np.zeros(3))
    assert masses["mass_above"] == pytest.approx(1 / 3)


def test_summarize_counts_seeds_against_the_targets():
    per_seed = [
        {"mass_above": 0.5, "mass_below": 0.4, "ess": 10.0},
        {"mass_above": 0.97, "mass_below": 0.0, "ess": 20.0},
        {"mass_above": 0.1, "mass_below": 0.85, "ess": 30.0},
    ]
    summary = smcp_toy.summarize(per_seed)
    assert summary["seeds_both_routes"] == 1
    assert summary["seeds_one_side_95"] == 1
    assert summary["ess"] == pytest.approx(20.0)
    assert summary["routes"] == 1.0


def test_registered():
    assert reproduce.REPRODUCTIONS["smcp-toy"] == "vimpc.experiments.smcp_toy:run"
    assert reproduce.get("smcp-toy") is smcp_toy.run


def test_small_toy_runs_and_draws(tmp_path):
    # A small version (64 particles, horizon 12, 1 seed, 3 CEM updates) of the same code
    # path: finite masses in [0, 1] and an ESS within [1, N] for every method.
    result = smcp_toy.toy(seeds=1, num_samples=64, horizon=12, cem_iterations=3)
    for label in ("smc-sir", "smc-sis", "cem"):
        (record,) = result["per_seed"][label]
        assert 0.0 <= record["mass_above"] + record["mass_below"] <= 1.0 + 1e-9
        assert 1.0 - 1e-4 <= record["ess"] <= 64.0 + 1e-3
        ((states, weights),) = result["paths"][label]
        assert states.shape == (64, 13, 3) and weights.shape == (64,)
    from vimpc.plotting.smc import draw_toy

    path = draw_toy(result["task"], result["paths"], tmp_path / "toy.png")
    assert path.exists() and path.stat().st_size > 0


@pytest.mark.slow
def test_full_reproduction_targets(tmp_path):
    out = smcp_toy.run(quick=False, out_dir=tmp_path, seed=0)
    rows = {row["label"]: row for row in out["rows"]}
    assert set(rows) == {"smc-sir", "smc-sis", "cem"}
    assert rows["cem"]["seeds_one_side_95"] == rows["cem"]["seeds"]
    assert rows["smc-sis"]["ess"] < 0.1 * rows["smc-sir"]["ess"]
    assert rows["smc-sir"]["seeds_both_routes"] >= 8  # issue 5
