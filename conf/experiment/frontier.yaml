# @package _global_
# Safety against sensing: every sensing policy (fixed square, periodic every 2 steps,
# risk-driven, heading, diamond) at every largest radius 0..7, sizes 15, 30 and 60, on the same
# 500 episodes per size, game controller with the GRU live. `make frontier` adds periodic k = 4
# at r = 3, 7 and the square-window risk and heading policies. The report draws the frontier
# (reports/frontier/); experiment=frontier_noise is the same with imperfect sensors.
episodes: 500

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      size: 15,30,60
      radius: range(0,8)
      sensing: fixed,periodic,risk,heading,diamond
