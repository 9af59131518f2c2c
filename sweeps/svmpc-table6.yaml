# Table 6 of Lambert et al. 2020 (SV-MPC, planar navigation, 4x4 obstacle grid) over
# 100 closed-loop trials per row: 4 seeds x 25 vmapped episodes of `vimpc run`, at the
# tuned settings of planar_nav (table 3; docs/tuning.md). Rows: SV-MPC with 32, 12 and
# 6 particles, MPPI with a fixed covariance (the paper's MPPI) and CEM. Unlike
# `vimpc reproduce svmpc-table6`, MPPI and CEM plan their first step with one
# iteration (no 30-iteration warm start; SV-MPC's own warm start is kept).
# Per-seed success rates are averaged with a 95 % interval over the 4 seeds.
name: svmpc-table6
command: run
fixed:
  task: planar_nav
  episodes: 25
grid:
  - planner: [svmpc]
    set: {num_particles: [32, 12, 6]}
    seed: &seeds {range: 4}
  - planner: [mppi_fixed_cov, cem]
    seed: *seeds
resources: {cpus: 1}
retries: 2
summary:
  metrics: [success_rate, mean_cost]
  compare:
    - a: {planner: svmpc, set.num_particles: 32}
      b: {planner: mppi_fixed_cov}
    - a: {planner: svmpc, set.num_particles: 32}
      b: {planner: cem}
