# CI's sweep (tests/experiments/test_sweep.py, docs/sweep.md): 2 planners x 2 tasks
# x 3 seeds of `vimpc run`, each a few seconds of work (short episodes, few samples).
name: smoke
command: run
fixed:
  episodes: 2
  set:
    task.episode_length: 10
    horizon: 8
    num_samples: 32
    num_iterations: 1
grid:
  task: [pointmass_wall, pointmass_obstacles]
  planner: [cem, mppi]
  seed: [0, 1, 2]
resources: {cpus: 1}
retries: 1
timeout_s: 300
summary:
  metrics: [mean_cost, success_rate]
  compare:
    - [cem, mppi]
