"""Per-(task, planner) settings: the one place where planners are tuned for tasks.

Tasks describe problems and carry no planner settings; a planner on a task that has
no entry here runs with its factory's plain defaults. ``TUNING[task][planner]`` holds
the keyword arguments given to the planner's factory (through
:func:`vimpc.planners.build_planner`) when that planner runs on that task; the
caller's settings (``--set key=value``, ``overrides=``) are applied on top. A
``horizon`` entry replaces the task's default planning horizon for that planner.

The settings are Python values (an entry may hold an optax optimiser), so they live
in a module rather than a data file. Every key is checked against the factory's
signature when an entry is looked up: an entry cannot hold a setting that has no
effect. Where a value comes from and how it was measured is in ``docs/tuning.md``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import optax

from vimpc.planners import PLANNERS, accepted_kwargs

# Table 3 of Lambert et al. 2020 (https://arxiv.org/abs/2011.07641): sigma^2 = 100
# in physical units, i.e. sigma = 10 m/s^2 over planar_nav's max_accel = 50 m/s^2.
_PLANAR_NAV_SIGMA = 10.0 / 50.0

# Table 4 of Okada & Taniguchi 2019 (https://arxiv.org/abs/1907.04202): K = 500
# samples, U = 5 iterations, for the MuJoCo tasks.
_TABLE4 = {"num_samples": 500, "num_iterations": 5, "init_std": 0.5}
_TABLE4_UNIFORM = {"num_samples": 500, "num_iterations": 5}
_TABLE4_SMC = {"num_samples": 500}
_TABLE4_SVTRAJOPT = {"num_iterations": 5}
# SV-MPC counts its samples per particle.
_TABLE4_SVMPC = {"samples_per_particle": 500, "num_iterations": 5, "init_std": 0.5}


def _locomotion() -> dict[str, dict[str, Any]]:
    # The table 4 budget for every planner (the same on each MuJoCo task).
    return {
        # 500 samples x 5 iterations at std 0.5 (table 4).
        "cem": _TABLE4,
        "mppi": _TABLE4,
        "mppi_fixed_cov": _TABLE4,
        "prop_cem": _TABLE4,
        "cmaes": _TABLE4,
        "pets": _TABLE4,
        "paets": _TABLE4,
        # 500 samples per particle, 5 SVGD iterations per step, initial spread 0.5.
        "svmpc": _TABLE4_SVMPC,
        "svmpc_plc": _TABLE4_SVMPC,
        # The table 4 sample budget (the uniform has no std).
        "random_shooting": _TABLE4_UNIFORM,
        # 500 particles (one SMC sweep per step, no iterations).
        "smc_sir": _TABLE4_SMC,
        "smc_sis": _TABLE4_SMC,
        # 5 SVGD iterations per plan.
        "svtrajopt": _TABLE4_SVTRAJOPT,
    }


_OBSTACLES = {"num_samples": 500, "num_iterations": 5, "init_std": 0.5}
_OBSTACLES_SVMPC = {"num_particles": 8, "samples_per_particle": 64, "noise_std": 0.5}
_WALL_SMC = {
    "num_samples": 1500,
    "noise_std": 1.0,
    "temperature": 0.1,
    "horizon": 50,
    "proposal": "mixture",
}
_NAV_OTHERS = {"num_samples": 256, "num_iterations": 1, "init_std": _PLANAR_NAV_SIGMA}
_NAV_SVMPC = {
    "num_particles": 32,
    "samples_per_particle": 8,
    "noise_std": _PLANAR_NAV_SIGMA,
    "step_size": _PLANAR_NAV_SIGMA**2,
    "kernel_normalisation": "kernel_sum",
    "temperature": 1e3,
    "elite_fraction": 0.1,
    "num_iterations": 1,
    "warmstart_iterations": 30,
    "prior_std": _PLANAR_NAV_SIGMA,
    "init_std": _PLANAR_NAV_SIGMA,
}
_NAV_MPPI = {
    "num_samples": 32,
    "num_iterations": 1,
    "init_std": _PLANAR_NAV_SIGMA,
    "temperature": 1e3,
    "normalize": False,
}
_MOTION = {"num_samples": 256, "num_iterations": 5, "init_std": 0.5}
_MOTION_SVMPC = {"num_particles": 8, "samples_per_particle": 32, "noise_std": 0.3}
_CARTPOLE = {"num_samples": 100, "num_iterations": 5, "init_std": 1.0}
_CARTPOLE_SVMPC = {"samples_per_particle": 100, "num_iterations": 5, "init_std": 1.0}


def _lambert_k(
    *, particles: int, per_particle: int, samples: int, sigma: float, **svmpc: Any
) -> dict[str, dict[str, Any]]:
    """Every planner at the budget of one column of Lambert et al.'s table 3.

    SV-MPC: ``particles`` x ``per_particle`` samples with its ``svmpc`` settings;
    MPPI and CEM: ``samples`` sequences, one iteration per step, sampling std
    ``sigma`` (normalised units), CEM with fixed spread and 10 % elites; the other
    planners get the same sample budget.
    """
    alpha = svmpc["temperature"]
    sv = {
        "num_particles": particles,
        "samples_per_particle": per_particle,
        "noise_std": sigma,
        "prior_std": sigma,
        "init_std": sigma,
        "elite_fraction": 0.1,
        **svmpc,
    }
    iterations = svmpc.get("num_iterations", 1)
    others = {"num_samples": samples, "num_iterations": iterations, "init_std": sigma}
    mppi = {**others, "temperature": alpha, "normalize": False}
    return {
        "svmpc": sv,
        "svmpc_plc": {k: v for k, v in sv.items() if k != "temperature"},
        "mppi_fixed_cov": mppi,
        "mppi": mppi,
        "cem": {
            **others,
            "elite_fraction": 0.1,
            "update_std": False,
            "smoothing": 0.0,
        },
        "prop_cem": others,
        "cmaes": others,
        "pets": others,
        "paets": others,
        "random_shooting": {"num_samples": samples, "num_iterations": iterations},
        "smc_sir": {"num_samples": samples},
        "smc_sis": {"num_samples": samples},
        # SV-TrajOpt differentiates the model: a simulator task raises a clear
        # error (vimpc.models.mujoco.NO_GRADIENT); one iteration like the rest.
        "svtrajopt": {"num_iterations": 1},
    }


# Table 3 of Lambert et al. 2020, "Manipulation": H = 64, 25 warm-start
# iterations, one per step, sigma^2 = 0.25 (controls in rad/s = normalised
# units), SV-MPC m = 4 x 32 samples, EU; MPPI and CEM 128 samples, alpha = 0.1
# (temperature 10 on raw costs), elites 10 %. The one deviation, as on
# planar_nav: epsilon = sigma^2 (the MPPI limit of app. F) with the kernel-sum
# normalisation, where table 3 has epsilon = 0.1 (row svmpc-eps0.1 of svmpc-arm).
# The prior is app. F's uniform one, as on the stochastic HalfCheetah below: the
# shifted-mixture prior at prior_std = sigma pulls the particles back at each of
# the 25 warm-start iterations (docs/mujoco.md measures both priors).
_ARM7 = _lambert_k(
    particles=4,
    per_particle=32,
    samples=128,
    sigma=0.5,
    temperature=10.0,
    step_size=0.25,
    kernel_normalisation="kernel_sum",
    num_iterations=1,
    warmstart_iterations=25,
    prior="uniform",
)
# Table 3, "Stoch. HalfCheetah": H = 30, 20 warm-start iterations, 5 per step,
# sigma^2 = 1, SV-MPC m = 5 x 32 samples, epsilon = 1, EU or PLC; MPPI and CEM 160
# samples, alpha = 1, elites 10 %. The one setting table 3 does not give is the
# spread of the shifted-mixture prior (app. C): at prior_std = sigma and epsilon =
# sigma^2 its gradient pulls a particle back onto its prior mean at every iteration,
# so 5 iterations per step move it no further than 1 would; SV-MPC uses the uniform
# prior of app. F here (prior_std -> infinity; docs/mujoco.md measures both).
_STOCHASTIC_CHEETAH = _lambert_k(
    particles=5,
    per_particle=32,
    samples=160,
    sigma=1.0,
    temperature=1.0,
    step_size=1.0,
    kernel_normalisation="kernel_sum",
    num_iterations=5,
    warmstart_iterations=20,
    prior="uniform",
)

TUNING: dict[str, dict[str, Mapping[str, Any]]] = {
    "pointmass_obstacles": {
        # 500 samples x 5 iterations at std 0.5 in normalised units.
        "cem": _OBSTACLES,
        "prop_cem": _OBSTACLES,
        "cmaes": _OBSTACLES,
        "pets": _OBSTACLES,
        # Collisions cost up to 10 per step, so colliding samples set the min-max
        # range of eq. (34); lambda 0.01 keeps the contrast among the
        # collision-free ones, which lambda 0.1 would leave near uniform.
        "mppi": {**_OBSTACLES, "temperature": 0.01},
        "mppi_fixed_cov": {**_OBSTACLES, "temperature": 0.01},
        # Table 4's budget (500 samples x 5 iterations, 10 % elites) at std 0.5;
        # executing the best-scoring component keeps the closed loop on one route.
        # The stratified allotment (K / M samples and own elites per component)
        # keeps the losing route alive so that a plan holds both routes of fig. 1;
        # the paper's update ends on one (docs/rules.md measures both).
        "paets": {**_OBSTACLES, "selection": "best", "component_sampling": "stratified"},
        # The same sample budget, drawn uniformly.
        "random_shooting": {"num_samples": 500, "num_iterations": 5},
        # 1000 particles, proposal std 0.5, temperature 0.05.
        "smc_sir": {"num_samples": 1000, "noise_std": 0.5, "temperature": 0.05},
        "smc_sis": {"num_samples": 1000, "noise_std": 0.5, "temperature": 0.05},
        # 8 particles x 64 samples, policy std 0.5 like the sampling planners.
        "svmpc": _OBSTACLES_SVMPC,
        "svmpc_plc": _OBSTACLES_SVMPC,
        # 5 SVGD iterations per plan.
        "svtrajopt": {"num_iterations": 5},
    },
    "pointmass_wall": {
        # 500 samples x 5 iterations at std 0.5 in normalised units.
        "cem": _OBSTACLES,
        "mppi": _OBSTACLES,
        "mppi_fixed_cov": _OBSTACLES,
        "prop_cem": _OBSTACLES,
        "cmaes": _OBSTACLES,
        "pets": _OBSTACLES,
        "paets": _OBSTACLES,
        # The same sample budget, drawn uniformly.
        "random_shooting": {"num_samples": 500, "num_iterations": 5},
        # 1500 particles as in Piché et al. 2019, sec. 4.1. Step-wise resampling
        # is myopic, so the horizon is 50 (30 stalls at the wall); half the
        # particles explore around 0 ("mixture") and half follow the shifted
        # plan. SIR resamples systematically (lower variance than multinomial).
        "smc_sir": {**_WALL_SMC, "resampling": "systematic"},
        "smc_sis": _WALL_SMC,
        # 8 particles x 64 samples, policy std 0.5 like the sampling planners.
        "svmpc": _OBSTACLES_SVMPC,
        "svmpc_plc": _OBSTACLES_SVMPC,
        # 5 SVGD iterations per plan.
        "svtrajopt": {"num_iterations": 5},
    },
    "planar_nav": {
        # Table 3: 32 particles x 8 samples, sigma^2 = 100, alpha = 1e-3 (EU
        # temperature 1e3 on raw costs), one iteration per step and 30 at the
        # first. The one deviation: epsilon = sigma^2 (the MPPI limit of app. F)
        # with the kernel-sum normalisation, where table 3 has epsilon = 10 with
        # the 1 / m of eq. (15); {"step_size": 0.004, "kernel_normalisation":
        # "mean"} is the literal setting (row svmpc-32-eq15 of svmpc-table6).
        "svmpc": _NAV_SVMPC,
        "svmpc_plc": _NAV_SVMPC,
        # Table 3: 32 samples, fixed sigma, one iteration per step, alpha = 1e-3
        # on raw costs: the MPPI baseline of table 6.
        "mppi_fixed_cov": _NAV_MPPI,
        # Table 3's budget under the VI-MPC rules (sigma matched, reset per step).
        "mppi": _NAV_MPPI,
        # Table 3 as for MPPI, fixed sigma; the elite fraction is not in table 3
        # and is 10 %.
        "cem": {
            "num_samples": 32,
            "num_iterations": 1,
            "init_std": _PLANAR_NAV_SIGMA,
            "elite_fraction": 0.1,
            "update_std": False,
            "smoothing": 0.0,
        },
        # 256 samples, one iteration per step, table 3's sigma.
        "prop_cem": _NAV_OTHERS,
        "cmaes": _NAV_OTHERS,
        "pets": _NAV_OTHERS,
        "paets": _NAV_OTHERS,
        # The same sample budget, drawn uniformly.
        "random_shooting": {"num_samples": 256, "num_iterations": 1},
        # 256 particles.
        "smc_sir": {"num_samples": 256},
        "smc_sis": {"num_samples": 256},
        # One SVGD iteration per plan.
        "svtrajopt": {"num_iterations": 1},
    },
    "motion_planning_2d": {
        # Fig. 5 of Lambert et al. (the paper lists no settings). Adam makes the
        # SVGD step independent of the 1e5 cost scale; the plain SGD refinement
        # needs a step below 2 / (largest curvature of log p).
        "svtrajopt": {
            "num_particles": 16,
            "num_iterations": 100,
            "refine_iterations": 50,
            "temperature": 100.0,
            "optimizer": optax.adam(0.1),
            "refine_step_size": 5e-4,
            "prior_std": 1.0,
            "smoothness_std": 0.1,
            "kernel": "rbf",
        },
        # 8 particles x 32 samples, policy std 0.3.
        "svmpc": _MOTION_SVMPC,
        "svmpc_plc": _MOTION_SVMPC,
        # 256 samples x 5 iterations at std 0.5.
        "cem": _MOTION,
        "mppi": _MOTION,
        "mppi_fixed_cov": _MOTION,
        "prop_cem": _MOTION,
        "cmaes": _MOTION,
        "pets": _MOTION,
        "paets": _MOTION,
        # The same sample budget, drawn uniformly.
        "random_shooting": {"num_samples": 256, "num_iterations": 5},
        # 256 particles.
        "smc_sir": {"num_samples": 256},
        "smc_sis": {"num_samples": 256},
    },
    "cartpole_swingup": {
        # A 2-core CPU budget, 100 samples x 5 iterations (PETS used 400 x 5).
        # Std 1 in normalised units: from rest no 1 s plan at std 0.5 reaches
        # much reward, and the oracle can stay hanging.
        "cem": _CARTPOLE,
        "mppi": _CARTPOLE,
        "mppi_fixed_cov": _CARTPOLE,
        "prop_cem": _CARTPOLE,
        "cmaes": _CARTPOLE,
        "pets": _CARTPOLE,
        "paets": _CARTPOLE,
        # 100 samples per particle, 5 SVGD iterations per step, initial spread 1.
        "svmpc": _CARTPOLE_SVMPC,
        "svmpc_plc": _CARTPOLE_SVMPC,
        # The same sample budget, drawn uniformly.
        "random_shooting": {"num_samples": 100, "num_iterations": 5},
        # 100 particles.
        "smc_sir": {"num_samples": 100},
        "smc_sis": {"num_samples": 100},
        # 5 SVGD iterations per plan.
        "svtrajopt": {"num_iterations": 5},
    },
    "halfcheetah": _locomotion(),
    "ant": _locomotion(),
    "hopper": _locomotion(),
    "walker2d": _locomotion(),
    # Lambert et al.'s manipulation and stochastic HalfCheetah (table 3).
    "arm7_reach": _ARM7,
    "stochastic_halfcheetah": _STOCHASTIC_CHEETAH,
    # Gymnasium environments (vimpc.tasks.gym_env), named by their env id.
    "Pendulum-v1": {
        # 20 steps (1 s; mbrl-lib: 15): from some random starts hanging down a
        # shorter plan never swings up. 100 samples x 5 iterations fit a 2-core
        # CPU.
        "pets": {"num_samples": 100, "horizon": 20},
    },
    "InvertedPendulum-v5": {
        # The motor's gear is 100: at the default std 0.5 (1.5 of the [-3, 3]
        # range) sampled sequences topple the pole within a few steps. The alive
        # reward ties every sequence that survives, so the terminal cost (below
        # one step's reward) is what ranks them; the min-max normalisation would
        # squash it next to the spread of the failing ones, hence raw costs and a
        # temperature of 0.02 (a terminal difference of 0.1 weighs e^5).
        "mppi": {
            "num_samples": 64,
            "num_iterations": 1,
            "init_std": 0.1,
            "normalize": False,
            "temperature": 0.02,
            "horizon": 10,
        },
    },
}

#: Settings of the MBRL loop (``vimpc train``) per task, in ``--set`` form
#: (``LoopConfig`` fields, ``train.<field>``), applied to a new run before the
#: user's ``--set``. The loop's defaults are table 4's (P = 20, members 4 x 200),
#: sized for MuJoCo locomotion on a GPU.
LOOP_TUNING: dict[str, tuple[str, ...]] = {
    # mbrl-lib's PETS on Pendulum: members 3 x 200; P = 5 particles (mbrl-lib:
    # 20) fit a 2-core CPU.
    "Pendulum-v1": ("rollouts_per_sample=5", "hidden=200,200,200"),
}


def _task_name(task: Any) -> str:
    return task if isinstance(task, str) else task.name


def tuned_settings(task: Any, planner: str) -> dict[str, Any]:
    """The tuned settings of ``planner`` on ``task`` (``{}`` when there are none).

    Args:
        task: a task, or its name (``task.name``).
        planner: a key of :data:`vimpc.planners.PLANNERS`.

    Returns:
        A fresh dict of factory keyword arguments.

    Raises:
        ValueError: an entry with a key that the planner's factory does not accept
            (the message names the task, the planner, the key and the valid keys),
            or an entry for a planner that is not registered.
    """
    name = _task_name(task)
    entry = TUNING.get(name, {}).get(planner)
    if entry is None:
        return {}
    if planner not in PLANNERS:
        raise ValueError(
            f"tuning for task {name!r} names planner {planner!r}, which is not "
            f"registered; valid planners: {', '.join(sorted(PLANNERS))}"
        )
    valid = accepted_kwargs(PLANNERS[planner]) - {"action_dim"}
    for key in entry:
        if key not in valid:
            raise ValueError(
                f"tuning for task {name!r}, planner {planner!r} has setting {key!r}, "
                f"which the factory does not accept; valid: {', '.join(sorted(valid))}"
            )
    return dict(entry)


def tuned_loop_settings(task: Any) -> tuple[str, ...]:
    """The tuned MBRL loop settings of ``task`` (a task or its name; ``()`` if none).

    The strings have the ``--set`` form of :func:`vimpc.rl.config.apply_overrides`.
    """
    return tuple(LOOP_TUNING.get(_task_name(task), ()))


def tuned_planners(task: Any) -> tuple[str, ...]:
    """The planners that have tuned settings for ``task`` (a task or its name)."""
    return tuple(sorted(TUNING.get(_task_name(task), {})))


def tuned_tasks(planner: str) -> tuple[str, ...]:
    """The tasks for which ``planner`` has tuned settings."""
    return tuple(sorted(name for name, row in TUNING.items() if planner in row))


def check_tuning() -> None:
    """Look up every entry of :data:`TUNING`, so that a bad key raises.

    Raises:
        ValueError: the first entry with a key its factory does not accept, or a
            loop setting that ``LoopConfig`` does not have.
    """
    from vimpc.rl.config import LoopConfig, apply_overrides

    for name, row in TUNING.items():
        for planner in row:
            tuned_settings(name, planner)
    for name, settings in LOOP_TUNING.items():
        try:
            apply_overrides(LoopConfig(), settings)
        except ValueError as err:
            raise ValueError(f"loop tuning for task {name!r}: {err}") from None


__all__ = [
    "LOOP_TUNING",
    "TUNING",
    "check_tuning",
    "tuned_loop_settings",
    "tuned_planners",
    "tuned_settings",
    "tuned_tasks",
]
