"""``vimpc plan`` on planar_nav with SV-MPC draws the plan its JSON reports (fig. 2)."""

import json

import numpy as np
import pytest

from vimpc import cli, routes
from vimpc.experiments import planning, svmpc_fig2

# A small SV-MPC (4 particles, horizon 8) on noiseless dynamics, so that a rollout
# does not depend on the batch it is in.
SETTINGS = (
    "num_particles=4",
    "samples_per_particle=4",
    "warmstart_iterations=2",
    "horizon=8",
    "task.noise_var=0.0",
)


def _recorders(monkeypatch, fake_plan=None):
    plans, drawn = [], []
    open_loop = planning.open_loop

    def recording_open_loop(*args, **kwargs):
        plans.append(fake_plan if fake_plan else open_loop(*args, **kwargs))
        return plans[-1]

    def recording_plot(task, positions, weights, path, **kwargs):
        drawn.append({"positions": positions, "weights": weights, **kwargs})
        return str(path)

    monkeypatch.setattr(planning, "open_loop", recording_open_loop)
    monkeypatch.setattr("vimpc.plotting.svmpc.plot_particle_rollouts", recording_plot)
    return plans, drawn


def _plan_cli(capsys, tmp_path, settings=()):
    argv = ["plan", "--task", "planar_nav", "--planner", "svmpc", "--json"]
    for setting in settings:
        argv += ["--set", setting]
    assert cli.main(argv + ["--out", str(tmp_path / "fig2")]) == 0
    payload = json.loads(capsys.readouterr().out)
    # --out is the folder: the figure is plan.png in it.
    assert payload["figure"] == str(tmp_path / "fig2" / "plan.png")
    return payload


def test_the_cli_draws_the_plan_that_its_json_summarises(capsys, tmp_path, monkeypatch):
    # open_loop is replaced by a made-up plan of 3 particles and 6 draws: the
    # figure must be drawn from this very plan, not from a run of its own.
    task = planning.make_task("planar_nav")
    rng = np.random.default_rng(0)
    plan = {
        "task": task,
        "planner_name": "svmpc",
        "component_states": rng.normal(size=(3, 9, 4)),
        "component_weights": np.array([0.5, 0.3, 0.2]),
        "sample_states": rng.normal(size=(6, 9, 4)),
        "sample_weights": np.full(6, 1 / 6),
        "modes": 2,
        "mode_mass": {"LL": 0.8, "RR": 0.2},
        "best_cost": 12.5,
        "ess": 2.5,
        "compile_s": 0.1,
    }
    plans, drawn = _recorders(monkeypatch, plan)
    payload = _plan_cli(capsys, tmp_path)
    (fig,) = drawn
    assert len(plans) == 1
    np.testing.assert_array_equal(fig["weights"], plan["component_weights"])
    np.testing.assert_array_equal(fig["means"], plan["component_states"][..., :2])
    # Draw i belongs to particle i mod 3.
    samples = plan["sample_states"][..., :2]
    np.testing.assert_array_equal(fig["positions"][1], samples[[1, 4]])
    assert (payload["modes"], payload["mode_mass"]) == (2, plan["mode_mass"])
    assert (payload["best_cost"], payload["ess"]) == (12.5, 2.5)


@pytest.mark.slow
def test_figure_draws_the_components_and_draws_that_the_json_reports(
    capsys, tmp_path, monkeypatch
):
    # The real plan (about 10 s of compiling on two cores).
    plans, drawn = _recorders(monkeypatch)
    payload = _plan_cli(capsys, tmp_path, SETTINGS)
    (plan,), (fig,) = plans, drawn
    task = plan["task"]
    # The figure receives the plan's own arrays: the particles' paths and weights
    # (the components) and its posterior draws grouped by particle.
    np.testing.assert_array_equal(fig["weights"], plan["component_weights"])
    np.testing.assert_array_equal(
        fig["means"], np.asarray(task.positions(plan["component_states"]))
    )
    np.testing.assert_array_equal(fig["positions"], svmpc_fig2.particle_rollouts(plan))
    assert fig["positions"].shape == (4, 256 // 4, 9, 2)
    # Row k < m of SV-MPC's posterior is particle k itself: the first draw of each
    # group is that particle's path, so the colours match the particles.
    np.testing.assert_array_equal(fig["positions"][:, 0], fig["means"])
    # The JSON's route mass is that of the drawn particle paths and weights.
    labels = routes.route_labels(fig["means"], task.route_points())
    modes, mass = routes.mode_mass(labels, fig["weights"])
    assert payload["mode_mass"] == pytest.approx(mass, abs=1e-12)
    assert payload["modes"] == modes
    assert payload["best_cost"] == plan["best_cost"] and payload["ess"] == plan["ess"]


def test_particle_rollouts_needs_a_draw_per_particle():
    plan = {
        "task": planning.make_task("planar_nav"),
        "component_weights": np.full(4, 0.25),
        "sample_states": np.zeros((3, 5, 4)),
    }
    with pytest.raises(ValueError, match="3 posterior draws for 4 particles"):
        svmpc_fig2.particle_rollouts(plan)
