# @package _global_
# Paper Fig. 5: time to destination of the DQN, game-theoretic and shortest-path (Dijkstra)
# o-agents against grid size, on the same 100 episodes per size (3 x 18 = 54 jobs).
# The radius is the default (3); the o-agent uses the GRU estimate as in paper_fig4.
defaults:
  - override /estimator: gru

# Runs per size.
episodes: 100

hydra:
  mode: MULTIRUN
  sweeper:
    params:
      controller: dqn,game,dijkstra
      # 15..100 in steps of 5.
      size: range(15,105,5)
