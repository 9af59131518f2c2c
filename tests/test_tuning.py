"""The per-(task, planner) settings of vimpc.tuning: every entry builds, bad keys raise."""

import numpy as np
import pytest

from vimpc import tuning
from vimpc.planners import PLANNERS, build_planner
from vimpc.tasks import TASKS, make_task
from vimpc.tasks.gym_env import ENV_SPECS, GYM_PREFIX
from vimpc.tuning import (
    LOOP_TUNING,
    TUNING,
    check_tuning,
    tuned_loop_settings,
    tuned_planners,
    tuned_settings,
)

ENTRIES = sorted((task, planner) for task, row in TUNING.items() for planner in row)


def _spec(name):
    # Gymnasium environments are tasks named by their env id, made as gym:ID.
    return name if name in TASKS else GYM_PREFIX + name


def test_the_config_names_only_registered_tasks_and_planners():
    assert set(TUNING) | set(LOOP_TUNING) <= set(TASKS) | set(ENV_SPECS)
    for row in TUNING.values():
        assert set(row) <= set(PLANNERS)


@pytest.mark.parametrize("task_name, planner", ENTRIES)
def test_every_entry_builds(task_name, planner):
    # Every key is a setting of the factory, so nothing is dropped on the way.
    if task_name not in TASKS:
        pytest.importorskip("gymnasium")
    task = make_task(_spec(task_name))
    settings = tuned_settings(task, planner)
    built = build_planner(
        planner, horizon=task.horizon, action_dim=task.action_dim, defaults=settings
    )
    assert built.horizon == settings.get("horizon", task.horizon)


def test_check_tuning_passes():
    check_tuning()


def test_a_bad_key_raises_at_lookup(monkeypatch):
    monkeypatch.setitem(TUNING, "pointmass_wall", {"smc_sis": {"resampling": "x"}})
    message = (
        "tuning for task 'pointmass_wall', planner 'smc_sis' has setting "
        "'resampling', which the factory does not accept; valid: "
    )
    with pytest.raises(ValueError, match=message) as err:
        tuned_settings("pointmass_wall", "smc_sis")
    valid = str(err.value).split("valid: ")[1].split(", ")
    assert "horizon" in valid and "num_samples" in valid and "resampling" not in valid
    with pytest.raises(ValueError, match="'resampling'"):
        check_tuning()


def test_an_entry_for_an_unregistered_planner_raises(monkeypatch):
    monkeypatch.setitem(TUNING, "pointmass_wall", {"nope": {"num_samples": 1}})
    with pytest.raises(ValueError, match="planner 'nope', which is not registered"):
        tuned_settings("pointmass_wall", "nope")


def test_tasks_without_an_entry_get_plain_defaults():
    assert tuned_settings("not_a_task", "mppi") == {}
    assert tuned_planners("not_a_task") == ()
    # A task object is looked up by its name.
    task = make_task("pointmass_obstacles")
    assert tuned_settings(task, "mppi") == tuned_settings(task.name, "mppi")
    assert tuned_planners(task) == tuple(sorted(PLANNERS))
    assert "planar_nav" in tuning.tuned_tasks("svmpc")


def test_lookup_returns_a_copy():
    first = tuned_settings("planar_nav", "svmpc")
    first["num_particles"] = 1
    assert tuned_settings("planar_nav", "svmpc")["num_particles"] == 32


def test_tasks_carry_no_tuning():
    for name in TASKS:
        assert not hasattr(make_task(name), "planner_defaults"), name


def test_planar_nav_keeps_the_table3_ratios():
    sv = tuned_settings("planar_nav", "svmpc")
    max_accel = make_task("planar_nav").max_accel
    # sigma^2 = 100 in units of max_accel = 50 m/s^2; epsilon = sigma^2.
    np.testing.assert_allclose((sv["noise_std"] * max_accel) ** 2, 100.0)
    np.testing.assert_allclose(sv["step_size"], sv["noise_std"] ** 2)
    assert (
        sv["samples_per_particle"],
        sv["warmstart_iterations"],
        sv["num_iterations"],
    ) == (
        8,
        30,
        1,
    )
    assert tuned_settings("planar_nav", "mppi")["temperature"] == 1e3  # alpha = 1e-3
    assert tuned_settings("planar_nav", "cem")["elite_fraction"] == 0.1


def test_loop_tuning_applies_under_the_users_settings(monkeypatch):
    from vimpc.rl.config import LoopConfig, apply_overrides

    assert tuned_loop_settings("cartpole_swingup") == ()
    tuned = tuned_loop_settings("Pendulum-v1")
    config = apply_overrides(LoopConfig(), tuned + ("rollouts_per_sample=2",))
    assert (config.rollouts_per_sample, config.hidden) == (2, (200, 200, 200))
    monkeypatch.setitem(LOOP_TUNING, "pointmass_wall", ("num_particle=3",))
    with pytest.raises(ValueError, match="loop tuning for task 'pointmass_wall'"):
        check_tuning()
