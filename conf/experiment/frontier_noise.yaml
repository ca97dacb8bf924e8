# @package _global_
# experiment=frontier with imperfect sensors: a visible x-agent is detected with probability 0.8
# per step, and a detection is reported in a random free neighbouring cell with probability 0.1
# (docs/model.md, "Imperfect sensors"). Same worlds and x-agent paths as experiment=frontier.
episodes: 2000
controller:
  max_risk: 0.05
env:
  detect_prob: 0.8
  position_noise: 0.1

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      size: 15,30,60
      radius: range(1,8)
      sensing: fixed,periodic,risk,heading,diamond
