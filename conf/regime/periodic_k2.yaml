# @package _global_
# Sensing regime: the square of radius 3 every second step, blind in between (gaps of one step).
defaults:
  - override /sensing: periodic
radius: 3
sensing:
  k: 2
env:
  detect_prob: 1.0
  sensing_delay: 0
