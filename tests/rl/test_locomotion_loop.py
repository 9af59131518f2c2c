"""MuJoCo tasks in the MBRL loop: the oracle planner's costs, a tiny run, settings."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("gymnasium")

from vimpc.experiments import _mbrl, paets_locomotion  # noqa: E402
from vimpc.rl import LoopConfig, apply_overrides, train  # noqa: E402
from vimpc.rl.loop import oracle_episodes, setup  # noqa: E402
from vimpc.tasks import make_task  # noqa: E402


@pytest.fixture(autouse=True)
def _standard_promotion():
    # As in test_loop.py: the foundation planner mixes int32 counts into floats.
    with jax.numpy_dtype_promotion("standard"):
        yield


def test_oracle_problem_costs_equal_the_simulated_rewards(key):
    # The oracle (MuJoCo through mujoco.rollout) scores a control sequence with the
    # same returns as stepping the host env with it from the same state.
    task = make_task("halfcheetah", action_scale=2.0)
    env = task.make_env()
    state = env.reset(key)
    rng = np.random.default_rng(0)
    controls = rng.uniform(-1.2, 1.2, (3, 4, task.action_dim)).astype(np.float32)
    problem = task.problem(jnp.asarray(state))
    costs = np.asarray(
        eqx.filter_jit(lambda p, k, u: p.evaluate(k, u))(
            problem, key, jnp.asarray(controls)
        )
    )
    assert costs.shape == (3, 1)
    for n in range(3):
        env.reset(key)
        s, total = state, 0.0
        for t in range(4):
            nxt = env.step(key, controls[n, t])
            total += float(
                task.reward(
                    jnp.asarray(s), jnp.asarray(controls[n, t]), jnp.asarray(nxt)
                )
            )
            s = nxt
        np.testing.assert_allclose(-costs[n, 0], total, rtol=1e-3, atol=1e-3)


def test_tiny_halfcheetah_run_and_oracle(tmp_path, key):
    settings = (
        "episodes=1",
        "hidden=16",
        "num_members=2",
        "rollouts_per_sample=2",
        "planner.num_samples=8",
        "planner.num_iterations=1",
        "planner.horizon=3",
        "task.episode_length=6",
        "train.max_epochs=2",
        "train.holdout_fraction=0",
        "train.normalize_targets=true",
    )
    config = apply_overrides(LoopConfig(task="halfcheetah", planner="pets"), settings)
    state, metrics = train(key, config, out_dir=tmp_path)
    assert list(metrics["kind"]) == ["random", "mpc"]
    assert np.all(np.isfinite(metrics["return"]))
    assert state.buffer.size == 12
    (episode,) = oracle_episodes(key, config, num_episodes=1)
    assert episode.states.shape == (7, 17) and np.isfinite(episode.total_return)


@pytest.mark.parametrize("planner", _mbrl.PLANNERS)
def test_locomotion_settings_build(planner):
    for task in paets_locomotion.LOCOMOTION_TABLE4:
        extra = paets_locomotion.planner_settings(planner, task)
        full = apply_overrides(
            LoopConfig(task=task, planner=planner),
            paets_locomotion.LOCOMOTION_FULL + extra,
        )
        built = setup(full)
        assert built.length == 1000 and full.rollouts_per_sample == 20
        assert (
            built.planner.horizon == paets_locomotion.LOCOMOTION_TABLE4[task]["horizon"]
        )
    quick = apply_overrides(
        LoopConfig(task="halfcheetah", planner=planner),
        paets_locomotion.LOCOMOTION_QUICK
        + paets_locomotion.planner_settings(planner, "halfcheetah")[1:],
    )
    assert setup(quick).task.episode_length == 200


def test_cached_result_written_before_new_train_settings_is_reused(tmp_path):
    # A result.json whose config predates settings added at their defaults is still
    # the same run: run_one returns it without training (the same code wrote it).
    import json

    from vimpc.experiments.provenance import code_version

    settings = ("episodes=1", "task.episode_length=4")
    config = apply_overrides(LoopConfig(task="cartpole_swingup"), settings).to_dict()
    for name in ("normalize_targets", "fixed_holdout"):
        config["train"].pop(name)
    cached = {
        "config": config,
        "returns": [1.0],
        "marker": "cached",
        "code_version": code_version(),
    }
    (tmp_path / "result.json").write_text(json.dumps(cached))
    out = _mbrl.run_one(
        task="cartpole_swingup",
        planner="pets",
        seed=0,
        settings=settings,
        out_dir=tmp_path,
    )
    assert out["marker"] == "cached"
