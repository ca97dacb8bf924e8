# @package _global_
# Paper Fig. 6: each estimator's accuracy and risk over horizons 1..10 (estimator.horizon), on the
# same 100 held-out x-agent trajectories (horizon_study.episodes) of the test split.
task: horizon

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      # The GRU against the Kalman filter and the reference estimators.
      estimator: gru,kalman,last_action,stationary,oracle
