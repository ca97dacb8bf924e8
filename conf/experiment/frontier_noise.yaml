# @package _global_
# experiment=frontier with imperfect sensors: a visible x-agent is detected with probability 0.8
# per step, and a detection is reported in a random free neighbouring cell with probability 0.1
# (docs/model.md, "Imperfect sensors"). Same worlds and x-agent paths as experiment=frontier.
# 3,000 episodes: the noise makes paired settings differ more often (a pilot of 2,000 at size
# 15 found 0.0105 discordant collisions per episode among the contenders, a power of 0.67 at
# the margin of 0.005; 0.8 needs about 2,600).
episodes: 3000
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
