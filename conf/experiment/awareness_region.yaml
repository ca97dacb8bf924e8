# @package _global_
# experiment=awareness with the calibrated regions as the belief (controller.belief=region: with
# a budget, a conformal shield). Paired with the none of experiment=awareness: run both into the
# same sweep folder (`make awareness`).
episodes: 2000
controller:
  belief: region

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      regime: fixed_r3,fixed_r1,periodic_k2,detect_p08,delay_1
      size: 15,30
      estimator: kalman,gru,goal,oracle
      controller.max_risk: null,0.05,0.01
