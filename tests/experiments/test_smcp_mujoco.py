"""``smcp-mujoco`` helpers: step curves, bootstrap bands, the late mean, Welch's test."""

import math

import numpy as np
import pytest

from vimpc.experiments import reproduce, smcp_mujoco
from vimpc.rl import smcp


def _rows(ends, returns):
    return [{"total_steps": e, "return": r} for e, r in zip(ends, returns, strict=True)]


def test_step_curve_holds_the_last_ended_episode():
    rows = _rows([200, 400, 600], [-5.0, -3.0, -1.0])
    grid = np.asarray([100.0, 200.0, 399.0, 400.0, 1000.0])
    got = smcp_mujoco.step_curve(rows, grid, "return")
    np.testing.assert_array_equal(got[1:], [-5.0, -5.0, -3.0, -1.0])
    assert math.isnan(got[0])


def test_bootstrap_band_brackets_the_mean_and_collapses_for_equal_seeds():
    data = np.asarray([[1.0, 2.0], [3.0, 2.0], [5.0, 2.0], [np.nan, 2.0]])
    mean, low, high = smcp_mujoco.bootstrap_band(data, resamples=2000)
    np.testing.assert_allclose(mean, [3.0, 2.0])
    assert low[0] < 3.0 < high[0] and 1.0 <= low[0] and high[0] <= 5.0
    # Every seed equal: every resample's mean is the value.
    assert low[1] == high[1] == 2.0


def test_late_mean_uses_the_last_forty_percent_of_the_steps():
    # 1000 steps: episodes ending after step 600 count (app. A.7: 150k-250k of 250k).
    rows = _rows([200, 400, 600, 800, 1000], [0.0, 0.0, 10.0, 20.0, 40.0])
    assert smcp_mujoco.late_mean(rows, 1000) == pytest.approx(30.0)


def test_welch_sir_vs_sac_against_the_closed_form():
    # Equal sizes and variances: df = 2 (n - 1) and t = diff / sqrt(2 s^2 / n).
    sir = [3.0, 4.0, 5.0]
    sac_values = [1.0, 2.0, 3.0]
    test = smcp_mujoco.welch_sir_vs_sac(sir, sac_values)
    assert test["t"] == pytest.approx(2.0 / math.sqrt(2.0 / 3.0))
    assert test["df"] == pytest.approx(4.0)
    # Student's t with 4 dof: P(T > t) = 1/2 - t (6 + t^2) / (2 (4 + t^2)^1.5).
    t = test["t"]
    p = 0.5 - t * (6 + t**2) / (2 * (4 + t**2) ** 1.5)
    assert test["p_value"] == pytest.approx(p, rel=1e-4)
    assert test["p_value_two_sided"] == pytest.approx(2 * p, rel=1e-4)
    # The hypothesis is one-sided: SIR below SAC gives p > 1/2.
    assert smcp_mujoco.welch_sir_vs_sac(sac_values, sir)["p_value"] == pytest.approx(
        1 - p, rel=1e-4
    )
    assert smcp_mujoco.welch_sir_vs_sac([1.0], sac_values)["p_value"] is None


def test_run_settings_follow_table_a3_and_the_particle_budget():
    full = smcp_mujoco.FULL
    settings = smcp_mujoco.run_settings(full, "HalfCheetah-v5", "smc-sir")
    assert "temperature=10.0" in settings and "horizon=20" in settings
    assert "num_samples=2500" in settings
    hopper = smcp_mujoco.run_settings(full, "Hopper-v5", "smc-sis")
    assert "temperature=1.0" in hopper and "horizon=10" in hopper
    cem = smcp_mujoco.run_settings(full, "Walker2d-v5", "cem")
    # 500 samples x 5 iterations = the 2500 of app. A.5.
    assert "num_samples=500" in cem and "planner.num_iterations=5" in cem
    assert not any(s.startswith("temperature") for s in cem)
    for env in full.envs:
        for method in ("smc-sir", "smc-sis", "cem", "random-shooting"):
            config = smcp.apply_smcp_overrides(
                smcp.SMCPConfig(), smcp_mujoco.run_settings(full, env, method)
            )
            budget = config.num_samples * dict(config.planner_overrides).get(
                "num_iterations", 1
            )
            assert budget <= smcp.MAX_PARTICLES


def test_smcp_mujoco_is_registered():
    assert reproduce.get("smcp-mujoco") is smcp_mujoco.run


@pytest.mark.slow
def test_tiny_reproduction_writes_rows_figures_and_reuses_its_runs(
    tmp_path, monkeypatch
):
    # Every method for 2 seeds of 60 Pendulum steps (40 random), tiny networks.
    tiny = smcp_mujoco.Budget(
        envs=("Pendulum-v1",),
        seeds=2,
        total_steps=60,
        num_samples=8,
        cem_samples=4,
        cem_iterations=2,
        horizon=2,
        settings=(
            "random_steps=40",
            "task.episode_length=20",
            "num_members=2",
            "hidden=8",
            "reward_width=8",
            "reward_depth=1",
            "sac.hidden_width=8",
            "sac.batch_size=8",
        ),
    )
    monkeypatch.setattr(smcp_mujoco, "QUICK", tiny)
    original = smcp_mujoco.sac.SACLoopConfig

    def short_sac(**kwargs):
        return original(
            **kwargs,
            random_steps=40,
            task_overrides=(("episode_length", 20),),
            sac=smcp_mujoco.sac.SACConfig(hidden_width=8, batch_size=8),
        )

    monkeypatch.setattr(smcp_mujoco.sac, "SACLoopConfig", short_sac)
    result = smcp_mujoco.run(quick=True, out_dir=tmp_path, seed=0)
    labels = [row["label"] for row in result["rows"]]
    assert labels == [*smcp_mujoco.METHODS, "sir-vs-sac"]
    welch = result["rows"][-1]
    assert welch["n_sir"] == welch["n_sac"] == 2
    assert 0.0 <= welch["p_value"] <= 1.0
    assert len(result["figures"]) == 3
    sir = result["rows"][0]
    assert len(sir["normalized_ess_mean"]) == len(sir["steps"])
    # A second call reads every run's cached result.json instead of training.
    monkeypatch.setattr(smcp_mujoco.smcp, "train", None)
    monkeypatch.setattr(smcp_mujoco.sac, "train", None)
    again = smcp_mujoco.run(quick=True, out_dir=tmp_path, seed=0)
    assert again["rows"][0]["mean_return"] == sir["mean_return"]
