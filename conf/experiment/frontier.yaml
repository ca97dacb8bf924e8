# @package _global_
# Safety against sensing: every sensing policy (fixed square, periodic every 2 steps, risk-driven,
# heading, diamond) at every largest radius 1..7, sizes 15, 30 and 60, on the same 2,000
# episodes per size (enough for a power near 0.8 at the margin of 0.005 where collisions are
# rarest; the report prints each size's power), the game controller with the gap-aware GRU live
# and the risk budget the value-of-awareness study confirmed (controller.max_risk = 0.05).
# `make frontier` adds fixed r = 0 (blind; every other policy at r = 0 is the same episodes, so
# they are not run) and runs the whole sweep again on seed 1, the confirmation episodes. The
# report draws the frontier (reports/frontier/); experiment=frontier_noise is the same with
# imperfect sensors.
episodes: 2000
controller:
  max_risk: 0.05

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      size: 15,30,60
      radius: range(1,8)
      sensing: fixed,periodic,risk,heading,diamond
