"""A SAC run from its directory (``vimpc.load``), as SMC's proposal and value, and the
checkpoint and resume of an SMCP run.

References: the loaded networks against the ones training returned, the SMC value
against ``V_psi(s) / (c T)`` computed from the networks directly, and a resumed run's
episodes against those of the same run uninterrupted.
"""

import json
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import vimpc
from vimpc.planners import build_planner
from vimpc.rl import sac, smcp

#: A JAX task (no gymnasium process): 40 random steps, then 2 policy episodes of 20.
TASK = "pointmass_wall"
LOOP = sac.SACLoopConfig(
    task=TASK,
    total_steps=80,
    random_steps=40,
    eval_episodes=0,
    sac=sac.SACConfig(hidden_width=8, batch_size=8, reward_scale=2.0),
    task_overrides=(("episode_length", 20),),
)


@pytest.fixture(scope="module")
def sac_run(tmp_path_factory):
    """``(run_dir, state)``: a SAC run directory as training leaves it.

    The networks are freshly initialised (training them is what tests/rl/test_sac.py
    checks); the buffer holds 80 transitions and the metrics 4 episodes.
    """
    out = tmp_path_factory.mktemp("sac") / "run"
    task = sac.make_rl_task(LOOP.task, dict(LOOP.task_overrides))
    learner = sac.init(
        jax.random.key(4),
        state_dim=task.state_dim,
        action_dim=task.action_dim,
        config=LOOP.sac,
    )
    rng = np.random.default_rng(0)
    buffer = sac.TransitionBuffer.empty(task.state_dim, task.action_dim)
    for _ in range(4):
        states = rng.uniform(size=(21, task.state_dim)).astype(np.float32)
        actions = rng.uniform(-1, 1, size=(20, task.action_dim)).astype(np.float32)
        buffer = buffer.add_episode(states, actions, -rng.uniform(size=20), False)
    metrics = [
        {"episode": i, "kind": kind, "return": -float(i), "total_steps": 20 * (i + 1)}
        for i, kind in enumerate(["random", "random", "sac", "sac"])
    ]
    state = sac.SACLoopState(4, 80, 0, jax.random.key(5), learner, buffer, metrics)
    out.mkdir(parents=True)
    (out / "config.json").write_text(json.dumps({"config": LOOP.to_dict(), "seed": 4}))
    sac.save_state(out, state, LOOP)
    return out, state


def _leaves(tree):
    return [np.asarray(x) for x in jax.tree.leaves(eqx.filter(tree, eqx.is_array))]


def test_load_gives_the_trained_networks_and_run(sac_run):
    out, state = sac_run
    run = vimpc.load(out)
    assert isinstance(run, vimpc.LoadedSAC)
    assert run.seed == 4 and run.episode == state.episode == 4
    assert run.config == LOOP
    for got, want in zip(
        _leaves(run.networks), _leaves(state.learner.networks), strict=True
    ):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(run.returns, [-2.0, -3.0])
    assert run.buffer.size == 80
    # The deterministic action is tanh of the policy's mean.
    obs = np.array([0.3, 0.6, 0.0], np.float32)
    mean, _ = state.learner.networks.policy(jnp.asarray(obs))
    np.testing.assert_allclose(
        run.act(jax.random.key(0), obs), np.tanh(np.asarray(mean)), rtol=1e-6
    )
    episode = run.run_episode(jax.random.key(1), length=5)
    assert episode.actions.shape == (5, 2) and np.all(np.abs(episode.actions) <= 1)


def test_smc_value_is_the_soft_value_over_reward_scale_and_temperature(sac_run):
    out, state = sac_run
    run = vimpc.load(out)
    states = jax.random.uniform(jax.random.key(2), (6, 3))
    value = run.smc_value(0.25)
    direct = np.asarray(jax.vmap(state.learner.networks.value)(states), np.float64)
    np.testing.assert_allclose(
        np.asarray(value.value(states)), direct / (2.0 * 0.25), rtol=1e-5, atol=1e-6
    )
    with pytest.raises(ValueError, match="temperature must be > 0"):
        run.smc_value(0.0)


def test_smc_planner_takes_sac_references(sac_run):
    out, _ = sac_run
    run = vimpc.load(out)
    task = run.task
    planner = build_planner(
        "smc_sir",
        horizon=4,
        action_dim=2,
        defaults={},
        overrides={
            "num_samples": 8,
            "temperature": 0.5,
            "proposal": f"sac:{out}",
            "value": f"sac:{out}",
        },
    )
    state = planner.init(jax.random.key(0))
    states = jax.random.uniform(jax.random.key(3), (5, 3))
    np.testing.assert_allclose(
        np.asarray(state.value.value(states)),
        np.asarray(run.smc_value(0.5).value(states)),
        rtol=1e-6,
    )
    # The proposal is the policy: its log-density is the squashed Gaussian's.
    actions, log_prob = state.proposal.sample(
        jax.random.key(5), states, jnp.zeros((5, 2))
    )
    np.testing.assert_allclose(
        np.asarray(run.proposal().log_prob(states, actions, jnp.zeros((5, 2)))),
        np.asarray(log_prob),
        rtol=1e-4,
        atol=1e-4,
    )
    problem = task.problem(task.initial_state(jax.random.key(0)))
    controls, _, _ = planner.plan(jax.random.key(6), state, problem)
    assert controls.shape == (4, 2) and bool(jnp.all(jnp.isfinite(controls)))


def test_bad_sac_references_are_named(sac_run, tmp_path):
    out, _ = sac_run

    def make(**overrides):
        return build_planner(
            "smc_sir", horizon=3, action_dim=2, defaults={}, overrides=overrides
        )

    with pytest.raises(ValueError, match="no run directory"):
        make(value=f"sac:{tmp_path / 'none'}")
    with pytest.raises(ValueError, match="is not a vimpc run directory"):
        make(proposal=f"sac:{tmp_path}")
    with pytest.raises(ValueError, match="acts in 2 dimensions, the planner in 3"):
        build_planner(
            "smc_sir",
            horizon=3,
            action_dim=3,
            defaults={},
            overrides={"proposal": f"sac:{out}"},
        )


def test_load_refuses_a_sac_config_it_cannot_read(tmp_path):
    (tmp_path / "config.json").write_text(
        json.dumps({"config": {"planner": "sac", "total_steps": -1}})
    )
    with pytest.raises(ValueError, match="is not a SAC run config"):
        vimpc.load(tmp_path)


# -- SMCP: checkpoint after every episode, resume to the same run --------------------

SMCP_SETTINGS = [
    "total_steps=80",
    "random_steps=40",
    "task.episode_length=20",
    "num_samples=16",
    "horizon=3",
    "num_members=2",
    "hidden=8,8",
    "reward_width=8",
    "reward_depth=1",
    "sac.hidden_width=8",
    "sac.batch_size=16",
]


def _trained(state):
    return (state.model, state.reward, state.learner, state.model_opt, state.reward_opt)


def test_smcp_checkpoint_round_trip(tmp_path):
    config = smcp.apply_smcp_overrides(smcp.SMCPConfig(), SMCP_SETTINGS)
    _, _, fresh = smcp.setup(config, jax.random.key(1))
    trainer = smcp.RewardTrainer(config.total_steps)
    fresh = fresh._replace(reward_opt=trainer.init(fresh.reward))
    rng = np.random.default_rng(1)
    states = rng.normal(size=(21, 3)).astype(np.float32)
    actions = rng.uniform(-1, 1, size=(20, 1)).astype(np.float32)
    state = fresh._replace(
        episode=2,
        steps=40,
        pending=3,
        buffer=fresh.buffer.add_episode(states, actions, -rng.uniform(size=20), False),
        metrics=[{"episode": 0, "kind": "random", "return": -1.5}],
    )
    smcp.save_state(tmp_path, state, config)
    _, _, template = smcp.setup(config, jax.random.key(2))
    template = template._replace(reward_opt=trainer.init(template.reward))
    back = smcp.load_state(tmp_path, config, template)
    assert (back.episode, back.steps, back.pending) == (2, 40, 3)
    assert back.metrics == state.metrics
    assert back.buffer.size == 20
    for got, want in zip(
        _leaves(_trained(back)), _leaves(_trained(state)), strict=True
    ):
        np.testing.assert_array_equal(got, want)
    with pytest.raises(ValueError, match="different configuration"):
        other = smcp.apply_smcp_overrides(config, ["horizon=4"])
        smcp.load_state(tmp_path, other, template)


#: What an episode row records that depends on the run (not on the clock).
_RECORDED = ("return", "total_steps", "model_nll", "fit_loss", "reward_mse")


class _StopError(Exception):
    pass


@pytest.mark.slow
def test_smcp_resume_continues_the_same_run(tmp_path):
    # Pendulum-v1 (gymnasium), as tests/rl/test_smcp.py's end-to-end run.
    config = smcp.apply_smcp_overrides(smcp.SMCPConfig(), SMCP_SETTINGS)
    key = jax.random.key(7)
    _, whole = smcp.train(key, config)

    def stop_after_three(event):
        if event["event"] == "episode" and event["episode"] == 2:
            raise _StopError

    out = tmp_path / "run"
    with pytest.raises(_StopError):
        smcp.train(key, config, out_dir=out, progress_fn=stop_after_three)
    kept = [
        json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()
    ]
    assert len(kept) == 3
    _, resumed = smcp.train(jax.random.key(99), config, out_dir=out, resume=True)
    assert [r["kind"] for r in resumed] == [r["kind"] for r in whole]
    for got, want in zip(resumed, whole, strict=True):
        for field in _RECORDED:
            if field in want:
                assert math.isclose(
                    got[field], want[field], rel_tol=1e-5, abs_tol=1e-6
                ), (
                    field,
                    got[field],
                    want[field],
                )


@pytest.mark.parametrize(
    ("setting", "needle"),
    [
        ("proposal=sac:{missing}", "no run directory"),
        ("value=sac:{empty}", "is not a vimpc run directory (no config.json)"),
    ],
)
def test_cli_bad_sac_reference_is_one_line_exit_2(setting, needle, tmp_path, capsys):
    from vimpc.cli import main

    setting = setting.format(missing=tmp_path / "missing", empty=tmp_path)
    argv = ["run", "--task", "planar_nav", "--planner", "smc_sir", "--set", setting]
    assert main([*argv, "--episodes", "1", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()
