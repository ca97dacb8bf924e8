# @package _global_
# Does acting on an estimate earn its keep? Navigation at sizes 15 and 30, r = 3, paired on the
# same 500 episodes per size: trust_horizon 0, 1, auto and 7 under both beliefs (the predicted
# distribution, or its calibrated region at level 1 - conformal.alpha) for each estimator. The
# reference without an estimator is its own command (`make trust` runs both into one sweep):
#   python -m sabench.run -m estimator=none size=15,30 radius=3 episodes=500
episodes: 500
radius: 3

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      size: 15,30
      estimator: gru,goal,kalman
      trust_horizon: 0,1,auto,7
      controller.belief: distribution,region
