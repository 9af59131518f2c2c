# The CPU-sized sibling of smcp-fig4.2.yaml: Pendulum-v1 at the budget of
# `vimpc reproduce smcp-mujoco --quick` (3000 steps, 250 particles, CEM 50 x 5,
# H = 5, 3 members x 200 x 3), SMCP-SIR, CEM in the learned model, and SAC, 3 seeds.
name: smcp-fig4.2-quick
command: train
fixed:
  env: Pendulum-v1
  set: {total_steps: 3000}
grid:
  - planner: [smcp]
    set: {planner: [smc_sir], num_samples: [250], horizon: [5], num_members: [3], hidden: [[200, 200, 200]]}
    seed: &seeds [0, 1, 2]
  - planner: [smcp]
    set: {planner: [cem], num_samples: [50], planner.num_iterations: [5], horizon: [5], num_members: [3], hidden: [[200, 200, 200]]}
    seed: *seeds
  - planner: [sac]
    set: {eval_episodes: [0]}
    seed: *seeds
resources: {cpus: 1}
retries: 1
summary:
  metrics: [late_return, final_return]
  curve: returns
  compare:
    - a: {planner: smcp, set.planner: smc_sir}
      b: {planner: sac}
    - a: {planner: smcp, set.planner: smc_sir}
      b: {planner: smcp, set.planner: cem}
