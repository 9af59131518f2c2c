# Fig. 6 of Okada & Taniguchi 2019: PaETS's mixture components M on HalfCheetah, 8
# MBRL trials each, table 4's settings (kappa 0.5, horizon 30). The text names M = 5
# as the best; the figure's values are not in the text, so M in {1, 2, 3, 5, 7, 10}.
name: paets-fig6
command: train
fixed:
  task: halfcheetah
  planner: paets
  episodes: 100
  set:
    rollouts_per_sample: 20
    num_members: 5
    hidden: [200, 200, 200, 200]
    planner.num_samples: 500
    planner.num_iterations: 5
    planner.horizon: 30
    planner.kappa: 0.5
    task.episode_length: 1000
    train.normalize_targets: true
    train.fixed_holdout: true
grid:
  set: {planner.num_components: [1, 2, 3, 5, 7, 10]}
  seed: {range: 8}
resources: {cpus: 2, gpus: 0}
retries: 2
summary:
  metrics: [returns_tail, final_return]
  tail: 10
  curve: returns
  compare:
    - a: {set.planner.num_components: 5}
      b: {set.planner.num_components: 1}
    - a: {set.planner.num_components: 5}
      b: {set.planner.num_components: 10}
