# Fig. 5 of Okada & Taniguchi 2019 (PaETS ablation): M x kappa of PaETS on the four
# locomotion tasks, 8 MBRL trials (seeds) each, table 4's settings (K = 500, P = 20,
# 5 iterations, 1000-step episodes, per-task horizon). The paper's text does not list
# the figure's values; M in {1, 5} x kappa in {0, 0.25, 0.5} covers PETS-like
# (M = 1, kappa = 0), GMM only, and table 4's kappa. The metric is the figure's
# asymptotic performance: the mean return of the last 10 episodes (returns_tail).
# A GPU per trial is what this needs (resources.gpus: 1 on a GPU cluster).
name: paets-fig5
command: train
fixed:
  planner: paets
  episodes: 100
  set:
    rollouts_per_sample: 20
    num_members: 5
    hidden: [200, 200, 200, 200]
    planner.num_samples: 500
    planner.num_iterations: 5
    task.episode_length: 1000
    train.normalize_targets: true
    train.fixed_holdout: true
grid:
  - &cell
    task: [halfcheetah]
    set: {planner.horizon: [30], planner.num_components: [1, 5], planner.kappa: [0.0, 0.25, 0.5]}
    seed: &seeds {range: 8}
  - {<<: *cell, task: [ant]}
  - {<<: *cell, task: [hopper], set: {planner.horizon: [60], planner.num_components: [1, 5], planner.kappa: [0.0, 0.25, 0.5]}}
  - {<<: *cell, task: [walker2d], set: {planner.horizon: [45], planner.num_components: [1, 5], planner.kappa: [0.0, 0.25, 0.5]}}
resources: {cpus: 2, gpus: 0}
retries: 2
summary:
  metrics: [returns_tail, final_return]
  tail: 10
  curve: returns
  compare:
    - a: {set.planner.num_components: 5, set.planner.kappa: 0.5}
      b: {set.planner.num_components: 1, set.planner.kappa: 0.5}
    - a: {set.planner.num_components: 5, set.planner.kappa: 0.5}
      b: {set.planner.num_components: 5, set.planner.kappa: 0.0}
