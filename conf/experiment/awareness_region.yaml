# @package _global_
# experiment=awareness with the calibrated regions as the belief (controller.belief=region: with
# a budget, a conformal shield), at size 15: every regime's gap model needs its own calibration
# of each estimator (made on demand, 1-2 minutes each at size 15, several at 30). Paired with the
# none of experiment=awareness: run both into the same sweep folder (`make awareness`).
episodes: 2000
controller:
  belief: region

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      regime: fixed_r3,fixed_r1,periodic_k2,detect_p08,delay_1
      size: 15
      estimator: kalman,gru,goal,oracle
      controller.max_risk: null,0.05,0.01
