# @package _global_
# Paper Fig. 4: the DQN and game-theoretic o-agents over grid size x observation radius.
# `python -m sabench.run experiment=paper_fig4` runs the whole sweep (2 x 18 x 8 = 288 jobs of 500
# paired episodes) into outputs/multirun/experiment=paper_fig4; re-running it resumes.
# The o-agent is the paper's whole flow: shortest path, the controller when an x-agent is seen,
# the GRU estimate while a recently seen one is hidden.
defaults:
  - override /estimator: gru

# Runs per cell ("total collisions out of 500 runs").
episodes: 500

hydra:
  # A figure is a sweep: no -m needed.
  mode: MULTIRUN
  sweeper:
    params:
      controller: dqn,game
      # 15..100 in steps of 5.
      size: range(15,105,5)
      # 0..7.
      radius: range(0,8)
