# No estimator: a hidden x-agent is forgotten at once and the flow never estimates.
# Schema: sabench.estimators.none.NoneConfig.
defaults:
  - base_none

# Registry key (sabench/estimators/__init__.py).
name: none
# Unused by none; kept so every estimator has the same keys.
horizon: 10
# Unused by none.
update_every: 1
# With env.n_oagents > 1: track the other o-agents too (false: seen in sight, forgotten
# when hidden).
track_oagents: true
# Unused by none.
max_gap: null
