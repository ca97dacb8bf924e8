# @package _global_
# Sensing regime: the whole square of radius 3 at every step, every x-agent in it detected.
defaults:
  - override /sensing: fixed
radius: 3
env:
  detect_prob: 1.0
  sensing_delay: 0
