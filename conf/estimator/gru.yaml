# A torch GRU over the x-agent's observed states, trained on simulated trajectories.
# Schema: sabench.estimators.gru.GRUConfig. The model is found by a hash of the keys below
# (all but horizon, update_every, track_oagents, max_gap, model_dir, train_if_missing) in
# baselines/models, then outputs/models; a missing one is trained on demand.
defaults:
  - base_gru

# Registry key (sabench/estimators/__init__.py).
name: gru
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
# Hidden units of the GRU.
hidden: 64
# k: states per training sequence (paper eq. 10).
history: 16
# Main loss: mse (paper eq. 13, RMSE of the move distribution) or ce (cross-entropy).
loss: mse
# Weight of the physics-informed loss (paper eq. 12; 0 in the paper's basic dynamics).
zeta: 0.0
# Weight of the main loss.
delta: 1.0
# Adam learning rate.
lr: 0.003
# Sequences per batch.
batch_size: 128
# Epoch limit.
max_epochs: 40
# Epochs without a better validation loss before training stops (early stopping).
patience: 5
# Seed of the training data split and of torch.
train_seed: 0
# Training data: x-agent trajectories simulated as in the env.
data:
  # Grid side of the training worlds.
  size: 15
  # Obstacle density of the training worlds.
  obstacle_density: 0.1
  # x-agent epsilon of the training trajectories.
  epsilon: 0.1
  # x-agent behaviour of the training trajectories.
  xagent_policy: epsilon_shortest
  # Training trajectories.
  n_train: 2000
  # Validation trajectories (early stopping).
  n_val: 300
  # Steps per trajectory.
  length: 96
  # The gap model: each trajectory is seen through one pair (scan_every, detect_prob)
  # drawn uniformly from these lists, with hidden runs of 1..hide_max steps after a
  # sighting with hide_prob ([1], [1.0] and 0: every step seen).
  scan_every: [1, 2, 3]
  detect_prob: [1.0, 0.8, 0.5]
  hide_prob: 0.05
  hide_max: 10
# Extra folder searched first for the model (then baselines/models, outputs/models).
model_dir: null
# Train the model when no file has its key (false: refuse instead).
train_if_missing: true
# A saved model's path (a .pt with its .json sidecar, as `python -m sabench.train` saves them):
# its settings win over this file's defaults and are recorded; null: found by the config's key.
model: null
