# @package _global_
# Paper Fig. 6: each estimator's accuracy, risk and calibrated regions over horizons 1..10
# (estimator.horizon), on the same 100 held-out x-agent trajectories (horizon_study.episodes) of
# the test split. `goal` (Bayesian goal inference on the map) is sabench's, beside the paper's.
task: horizon

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      # The GRU against the Kalman filter and the reference estimators.
      estimator: gru,goal,kalman,last_action,stationary,oracle
