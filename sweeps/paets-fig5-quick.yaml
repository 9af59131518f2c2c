# The CPU-sized sibling of paets-fig5.yaml, on cart-pole swing-up: M in {1, 5} x
# kappa in {0, 0.5} of PaETS, 3 seeds, 5 MPC episodes of 100 steps after the random
# one (the pets-cartpole budget, shortened). Welch's tests: the GMM (M = 5 against 1
# at kappa 0.5) and the entropy bonus (kappa 0.5 against 0 at M = 5).
name: paets-fig5-quick
command: train
fixed:
  task: cartpole_swingup
  planner: paets
  episodes: 5
  set:
    rollouts_per_sample: 5
    num_members: 5
    hidden: [128, 128, 128]
    task.episode_length: 100
    train.max_epochs: 20
grid:
  set: {planner.num_components: [1, 5], planner.kappa: [0.0, 0.5]}
  seed: [0, 1, 2]
resources: {cpus: 1}
retries: 1
summary:
  metrics: [returns_tail, final_return]
  tail: 3
  curve: returns
  compare:
    - a: {set.planner.num_components: 5, set.planner.kappa: 0.5}
      b: {set.planner.num_components: 1, set.planner.kappa: 0.5}
    - a: {set.planner.num_components: 5, set.planner.kappa: 0.5}
      b: {set.planner.num_components: 5, set.planner.kappa: 0.0}
    - a: {set.planner.num_components: 5, set.planner.kappa: 0.5}
      b: {set.planner.num_components: 1, set.planner.kappa: 0.0}
