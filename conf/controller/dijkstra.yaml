# Shortest path on the static map, ignoring x-agents (the paper's "optimal strategy").
# Schema: sabench.controllers.dijkstra.DijkstraConfig.
defaults:
  - base_dijkstra

# Registry key (sabench/controllers/__init__.py).
name: dijkstra
# Risk budget delta: the shortest path behind a shield; a move whose predicted collision
# probability exceeds it is replaced by the allowed move nearest the goal. null: no budget.
max_risk: null
