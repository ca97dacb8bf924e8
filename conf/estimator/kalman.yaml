# A filterpy constant-velocity Kalman filter on the position: the classical baseline.
# Schema: sabench.estimators.kalman.KalmanConfig.
defaults:
  - base_kalman

# Registry key (sabench/estimators/__init__.py).
name: kalman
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
# Variance of the white-noise acceleration (cells^2 / step^4).
process_var: 0.5
# Variance of an observed position (cells^2); observations are exact cells.
measurement_var: 0.05
# Initial position variance of a new track.
init_pos_var: 0.05
# Initial velocity variance of a new track.
init_vel_var: 1.0
