# Shortest path on the static map, ignoring x-agents (the paper's "optimal strategy").
# Schema: sabench.controllers.dijkstra.DijkstraConfig.
defaults:
  - base_dijkstra

# Registry key (sabench/controllers/__init__.py).
name: dijkstra
