# o-agents pool their detections each step: each sends what it sees now to the o-agents within
# `range` cells, at most `budget_cells` cells a step (docs/model.md "Many o-agents").
# Schema: sabench.perception.SharedPerceptionConfig.
defaults:
  - base_shared

# Registry key (sabench/perception.py).
name: shared
# Chebyshev distance (cells) within which another o-agent receives a sender's detections.
range: 5
# Cells an o-agent may send per step; null: no limit, 0: nothing is sent.
budget_cells: null
# What is sent: detections (the agents it sees now), or tracks (also the last sighting of every
# x-agent its estimator holds within its trust horizon, with its age: a receiver takes one
# fresher than its own as a sighting of that age, so a hidden x-agent can be known from a
# teammate's sighting).
share: detections
