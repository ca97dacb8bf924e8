# @package _global_
# The shapes of paper_fig4 and paper_fig5 on tiny grids, for CI and `make baseline-check`:
# three controllers x three sizes x three radii (27 jobs of 20 episodes). Its horizon-study
# counterpart is smoke_horizon.
defaults:
  - override /estimator: gru

episodes: 20

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      controller: dqn,game,dijkstra
      size: 8,12,16
      radius: 0,2,4
