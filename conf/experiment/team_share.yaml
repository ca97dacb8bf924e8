# @package _global_
# Does sharing what o-agents see pay? The game controller (GRU estimator) at radius 1 and 2,
# where a teammate within range often sees an x-agent that an o-agent cannot: 30% obstacles,
# m = 4 and 8 o-agents among 4 x-agents on the 15 x 15 grid, 2,000 episodes, each perception on
# the same episodes. This file alone runs perception=independent; `make team-share` also runs
# `perception=shared perception.range=8 perception.share=detections,tracks` into the same folder,
# then the report's paired effect of sharing (shared minus independent, episode by episode).
defaults:
  - override /estimator: gru
  - override /controller: game

episodes: 2000
env:
  n_xagents: 4
  obstacle_density: 0.3

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      radius: 1,2
      env.n_oagents: 4,8
