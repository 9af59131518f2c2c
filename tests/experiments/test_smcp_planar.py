"""The smcp-planar reproduction: row statistics on known episodes, a tiny end to end."""

import jax.numpy as jnp
import numpy as np
import pytest

from vimpc import control, stats
from vimpc.experiments import reproduce, smcp_planar
from vimpc.tasks import make_task


def _episode(points):
    """An EpisodeResult of 2-step episodes through ``points[E, 3, 2]`` at rest."""
    points = np.asarray(points, np.float32)
    states = np.concatenate([points, np.zeros_like(points)], axis=-1)
    e = points.shape[0]
    task = make_task("planar_nav")
    success = np.asarray([bool(task.success(jnp.asarray(s))) for s in states])
    return control.EpisodeResult(
        states=jnp.asarray(states),
        actions=jnp.zeros((e, 2, 2)),
        costs=jnp.asarray(np.arange(e * 2, dtype=np.float32).reshape(e, 2)),
        success=jnp.asarray(success),
        info=None,
    ), task


def test_row_counts_successes_crashes_and_costs():
    # At the goal; inside the obstacle at (-6, -6); short of the goal; at the goal.
    result, task = _episode(
        [
            [[-9, -9], [0, 9], [9, 9]],
            [[-9, -9], [-6, -6], [-6, -6]],
            [[-9, -9], [0, 0.5], [5, 9]],
            [[-9, -9], [9, 0], [9.5, 9]],
        ]
    )
    row = smcp_planar.episode_row("x", result, task)
    assert (row["successes"], row["trials"]) == (2, 4)
    assert row["success_rate"] == 0.5 and row["crash_rate"] == 0.25
    assert row["success_ci95"] == list(stats.wilson_interval(2, 4))
    # Episode costs 0+1, 2+3, 4+5, 6+7.
    assert row["mean_cost"] == pytest.approx((1 + 5 + 9 + 13) / 4)
    assert row["final_distance"] == pytest.approx(
        (0 + np.hypot(15, 15) + 4 + 0.5) / 4, rel=1e-6
    )


def test_registered():
    assert reproduce.get("smcp-planar") is smcp_planar.run
    config = smcp_planar.sac_config(smcp_planar.FULL)
    assert config.task == "planar_nav" and config.sac.reward_scale == 0.01


@pytest.mark.slow
def test_tiny_run_gives_every_row(tmp_path, monkeypatch):
    tiny = smcp_planar.Budget(
        sac_steps=40,
        episodes=2,
        task_overrides=(("collision_cost", 2000.0), ("episode_length", 20)),
    )
    monkeypatch.setattr(smcp_planar, "QUICK", tiny)
    result = smcp_planar.run(quick=True, out_dir=tmp_path, seed=0)
    assert [r["label"] for r in result["rows"]] == list(smcp_planar.ROWS)
    for row in result["rows"]:
        assert row["trials"] == 2 and 0 <= row["success_rate"] <= 1
    assert (tmp_path / "results.json").is_file()
    # A second call reuses the finished SAC run.
    again = smcp_planar.run(quick=True, out_dir=tmp_path, seed=0)
    assert again["rows"] == result["rows"]
