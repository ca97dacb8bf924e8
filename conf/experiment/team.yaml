# @package _global_
# Many o-agents (docs/model.md "Many o-agents"): m = 1, 2, 4, 8 o-agents among 4 x-agents on the
# 15 x 15 grid at radius 3, each perception setting and every controller (GRU estimator), on the
# same 500 episodes. `make team` runs it; committed as baselines/team, reported in reports/team.
defaults:
  - override /estimator: gru

episodes: 500
env:
  n_xagents: 4

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      env.n_oagents: 1,2,4,8
      perception: independent,shared
      controller: game,dijkstra,dqn
