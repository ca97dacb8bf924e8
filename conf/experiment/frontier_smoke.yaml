# @package _global_
# The shape of experiment=frontier on tiny grids (CI): every policy at radii 0, 2, 4, sizes 8
# and 12, 20 episodes.
episodes: 20

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      size: 8,12
      radius: 0,2,4
      sensing: fixed,periodic,risk,heading,diamond
