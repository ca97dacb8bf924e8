# @package _global_
# Sensing regime: radius 3 at every step, each x-agent in it detected with probability 0.8
# (missed detections make gaps).
defaults:
  - override /sensing: fixed
radius: 3
env:
  detect_prob: 0.8
  sensing_delay: 0
