# The CPU-sized sibling of svmpc-table6.yaml: 100-step episodes (the paper's are
# 300), 3 seeds x 4 episodes per row, SV-MPC with 32 and 6 particles, MPPI, CEM.
name: svmpc-table6-quick
command: run
fixed:
  task: planar_nav
  episodes: 4
  set: {task.episode_length: 100}
grid:
  - planner: [svmpc]
    set: {num_particles: [32, 6]}
    seed: &seeds [0, 1, 2]
  - planner: [mppi_fixed_cov, cem]
    seed: *seeds
resources: {cpus: 1}
retries: 1
summary:
  metrics: [success_rate, mean_cost]
  compare:
    - a: {planner: svmpc, set.num_particles: 32}
      b: {planner: mppi_fixed_cov}
