# @package _global_
# The shape of paper_fig6 on a tiny grid: every estimator on the same 20 held-out trajectories.
task: horizon
size: 10

horizon_study:
  episodes: 20

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      estimator: gru,goal,kalman,last_action,stationary,oracle
