# The x-agent repeats its last observed move (a reference point).
# Schema: sabench.estimators.reference.LastActionConfig.
defaults:
  - base_last_action

# Registry key (sabench/estimators/__init__.py).
name: last_action
# Horizons 1..H of every rollout.
horizon: 10
# Steps between two rollouts of one x-agent (predict n steps, refresh every n).
update_every: 1
# With env.n_oagents > 1: track the other o-agents too (false: seen in sight, forgotten
# when hidden).
track_oagents: true
# Most unseen steps between two sightings of one track (null: horizon); a longer gap
# starts a new track.
max_gap: null
