# @package _global_
# The value of awareness in the loop: the game controller with each estimator against none, on
# the same 2,000 episodes per size, in five sensing regimes (conf/regime/), under eq. 9 and under
# risk budgets (controller.max_risk) of 0.05 and 0.01; the predicted distribution as the belief.
# The calibrated regions as the belief are experiment=awareness_region, into the same sweep
# folder (`make awareness` runs both, then the report: awareness.csv, awareness.png).
episodes: 2000

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      regime: fixed_r3,fixed_r1,periodic_k2,detect_p08,delay_1
      size: 15,30
      estimator: none,kalman,gru,goal,oracle
      controller.max_risk: null,0.05,0.01
