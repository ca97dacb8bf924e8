# @package _global_
# Many o-agents (docs/model.md "Many o-agents"): m = 1, 2, 4, 8 o-agents among 4 x-agents on the
# 15 x 15 grid at radius 3, each perception setting, on the same 500 episodes. This file runs the
# controllers of the decision flow with the GRU estimator (game, dijkstra); `make team` also runs,
# into the same folder, the DQN trained among 8 o-agents (TEAM_PASSES in the Makefile) and the
# end-to-end learned policies, which use no estimator (ppo_team, recurrent_ppo with
# estimator=none). Committed as baselines/team, reported in reports/team.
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
      controller: game,dijkstra
