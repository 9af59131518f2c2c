# The CPU-sized sibling of paets-fig6.yaml: HalfCheetah with the budget of
# `vimpc reproduce paets-locomotion --quick` (torques in [-1, 1], 200-step episodes,
# 64 samples x 3 iterations, H = 10), M in {1, 5}, 2 seeds. About 20 min per trial on
# two cores: hours for the grid.
name: paets-fig6-quick
command: train
fixed:
  task: halfcheetah
  planner: paets
  episodes: 10
  set:
    random_episodes: 5
    rollouts_per_sample: 2
    num_members: 5
    hidden: [200, 200, 200]
    planner.num_samples: 64
    planner.num_iterations: 3
    planner.horizon: 10
    planner.kappa: 0.5
    task.episode_length: 200
    task.action_scale: 1.0
    train.max_epochs: 40
    train.holdout_fraction: 0
    train.normalize_targets: true
grid:
  set: {planner.num_components: [1, 5]}
  seed: [0, 1]
resources: {cpus: 1}
retries: 1
summary:
  metrics: [returns_tail, final_return]
  tail: 5
  curve: returns
  compare:
    - a: {set.planner.num_components: 5}
      b: {set.planner.num_components: 1}
