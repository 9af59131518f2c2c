"""The smcp-planar-value reproduction: registration, the state sampler, a tiny end to end."""

import jax
import numpy as np
import pytest

from vimpc.experiments import reproduce, smcp_planar_value
from vimpc.rl import value_iteration as vi


def test_registered():
    assert reproduce.get("smcp-planar-value") is smcp_planar_value.run
    assert dict(smcp_planar_value.FULL.task_overrides) == {"collision_cost": 2000.0}


def test_the_sampler_covers_the_map_and_its_margin(key):
    budget = smcp_planar_value.FULL
    states = np.asarray(smcp_planar_value.planar_state_sampler(budget)(key, 20000))
    assert states.shape == (20000, 4)
    reach, speed = budget.position_range, budget.max_speed
    assert np.all(np.abs(states[:, :2]) <= reach) and np.all(
        np.abs(states[:, 2:]) <= speed
    )
    # Past the map's border (11) on every side, and a share at rest.
    assert states[:, :2].min() < -12 and states[:, :2].max() > 12
    at_rest = np.all(states[:, 2:] == 0.0, axis=1).mean()
    assert at_rest == pytest.approx(budget.at_rest, abs=0.02)  # 4 sigma at 20 000


@pytest.mark.slow
def test_tiny_run_gives_every_row(tmp_path, monkeypatch):
    tiny = smcp_planar_value.Budget(
        episodes=2,
        value=vi.ValueIterationConfig(steps=20, batch_size=32, width=16, depth=1),
        task_overrides=(("collision_cost", 2000.0), ("episode_length", 20)),
    )
    monkeypatch.setattr(smcp_planar_value, "QUICK", tiny)
    result = smcp_planar_value.run(quick=True, out_dir=tmp_path, seed=0)
    assert [r["label"] for r in result["rows"]] == list(smcp_planar_value.ROWS)
    for row in result["rows"]:
        assert row["trials"] == 2 and 0 <= row["success_rate"] <= 1
    assert (tmp_path / "results.json").is_file()
    assert (tmp_path / "value" / "cost_to_go.eqx").is_file()
    # A second call reuses the fitted value (and so gives the same rows).
    again = smcp_planar_value.run(quick=True, out_dir=tmp_path, seed=0)
    assert again["rows"] == result["rows"]
    assert jax.numpy.isfinite(again["settings"]["value_final_loss"])
