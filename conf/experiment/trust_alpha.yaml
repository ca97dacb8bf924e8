# @package _global_
# What each level of coverage costs in steps and buys in collisions: the game controller acting
# on calibrated regions (controller.belief=region) at trust_horizon auto, over conformal.alpha,
# paired on the same 500 episodes per size (r = 3).
episodes: 500
radius: 3
trust_horizon: auto
controller:
  belief: region

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      size: 15,30
      estimator: gru,goal,kalman
      conformal.alpha: 0.2,0.1,0.05,0.01
