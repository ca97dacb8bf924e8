# @package _global_
# experiment=awareness in small (the fast tests): two regimes at size 8, 40 episodes.
episodes: 40
size: 8

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      regime: fixed_r3,periodic_k2
      estimator: none,gru,oracle
      controller.max_risk: null,0.05
