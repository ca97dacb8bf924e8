# Each o-agent acts on its own detections only (the default; with env.n_oagents=1 nothing else
# is possible). Schema: sabench.perception.IndependentPerceptionConfig.
defaults:
  - base_independent

# Registry key (sabench/perception.py).
name: independent
