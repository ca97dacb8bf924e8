# @package _global_
# Sensing regime: the whole square of radius 1 at every step (x-agents seen late and briefly).
defaults:
  - override /sensing: fixed
radius: 1
env:
  detect_prob: 1.0
  sensing_delay: 0
