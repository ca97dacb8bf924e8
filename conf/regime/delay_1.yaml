# @package _global_
# Sensing regime: radius 3 at every step, every report one step late (each sighting is of age 1).
defaults:
  - override /sensing: fixed
radius: 3
env:
  detect_prob: 1.0
  sensing_delay: 1
