# Fig. 4.2 of Piche et al. 2019 (SMCP) over 20 seeds: SMCP-SIR and SMCP-SIS (SAC as
# proposal and value, planning in a learned model), CEM and random shooting in the
# same learned model (`vimpc train --planner smcp`), and SAC alone (`--planner sac`)
# on HalfCheetah, Hopper and Walker2d (gymnasium v5), 250k steps each, at most 2500
# particles per step (app. A.5), table A.3's temperatures and horizons: the budget of
# `vimpc reproduce smcp-mujoco` (docs/smcp.md), one trial per method, env and seed,
# so that a cluster runs them side by side. The metric is app. A.7's: the mean return
# of the episodes that end in the last 40 % of the steps (late_return); the test is
# Welch's (two-sided here; the paper's one-sided SIR > SAC is half of it when t > 0).
name: smcp-fig4.2
command: train
fixed:
  set: {total_steps: 250000}
grid:
  - {planner: [smcp], env: [HalfCheetah-v5], set: {planner: [smc_sir, smc_sis], num_samples: [2500], horizon: [20], temperature: [10.0]}, seed: &seeds {range: 20}}
  - {planner: [smcp], env: [HalfCheetah-v5], set: {planner: [cem], num_samples: [500], planner.num_iterations: [5], horizon: [20]}, seed: *seeds}
  - {planner: [smcp], env: [HalfCheetah-v5], set: {planner: [random_shooting], num_samples: [2500], horizon: [20]}, seed: *seeds}
  - {planner: [sac], env: [HalfCheetah-v5], set: {eval_episodes: [0]}, seed: *seeds}
  - {planner: [smcp], env: [Hopper-v5], set: {planner: [smc_sir, smc_sis], num_samples: [2500], horizon: [10], temperature: [1.0]}, seed: *seeds}
  - {planner: [smcp], env: [Hopper-v5], set: {planner: [cem], num_samples: [500], planner.num_iterations: [5], horizon: [10]}, seed: *seeds}
  - {planner: [smcp], env: [Hopper-v5], set: {planner: [random_shooting], num_samples: [2500], horizon: [10]}, seed: *seeds}
  - {planner: [sac], env: [Hopper-v5], set: {eval_episodes: [0]}, seed: *seeds}
  - {planner: [smcp], env: [Walker2d-v5], set: {planner: [smc_sir, smc_sis], num_samples: [2500], horizon: [20], temperature: [10.0]}, seed: *seeds}
  - {planner: [smcp], env: [Walker2d-v5], set: {planner: [cem], num_samples: [500], planner.num_iterations: [5], horizon: [20]}, seed: *seeds}
  - {planner: [smcp], env: [Walker2d-v5], set: {planner: [random_shooting], num_samples: [2500], horizon: [20]}, seed: *seeds}
  - {planner: [sac], env: [Walker2d-v5], set: {eval_episodes: [0]}, seed: *seeds}
resources: {cpus: 2, gpus: 0}
retries: 2
summary:
  metrics: [late_return, final_return]
  curve: returns
  compare:
    - a: {planner: smcp, set.planner: smc_sir}
      b: {planner: sac}
    - a: {planner: smcp, set.planner: smc_sir}
      b: {planner: smcp, set.planner: cem}
