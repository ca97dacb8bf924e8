# stable-baselines3 DQN (MlpPolicy, two hidden layers of 128; paper Sec. IV-A) inside the flow.
# Schema: sabench.controllers.dqn.DQNConfig. One model per radius, found by a hash of the keys
# below (all but model_dir, train_if_missing, model, belief, max_risk and revisit_cost) and the
# radius, in baselines/models, then outputs/models; a missing one is trained on demand.
defaults:
  - base_dqn

# Registry key (sabench/controllers/__init__.py).
name: dqn
# Seed of the model (SB3 seed=) and of its training worlds.
train_seed: 0
# Hidden layers of the q-network.
net_arch: [128, 128]
# The world the DQN is trained in (the radius is the run's).
env:
  # Grid side of training worlds.
  size: 15
  # Obstacle density.
  obstacle_density: 0.1
  # Number of x-agents.
  n_xagents: 1
  # x-agent epsilon.
  epsilon: 0.1
  # x-agent behaviour.
  xagent_policy: epsilon_shortest
  # The DQN's reward: per step of shortest-path distance gained,
  reward_progress: 1.0
  # the cost of every step,
  reward_step: 0.1
  # the cost of every collision (twice the game controller's chi = 10: with 10 the DQN, trained
  # with the GRU live, collided as often as the shortest path; see sabench/controllers/dqn.py),
  reward_collision: 20.0
  # and the bonus for reaching the goal (GridWorldEnv's reward).
  reward_goal: 10.0
  # o-agents of the training world: 1, the single o-agent among x-agents; m > 1, the DQN is one
  # of m o-agents whose teammates decide with the network being trained (shared-policy
  # self-play, sabench/controllers/dqn_train.py). Part of the key only when not 1.
  n_oagents: 1
  # With n_oagents > 1: when two o-agents collide, meet or every_step (sabench/envs/meetings.py);
  # a meeting costs reward_collision.
  oagent_conflicts: meet
  # Cost of reaching the step limit without arriving, which then ends the training episode as a
  # failure (not bootstrapped); 0: a plain time limit. Part of the key only when not 0.
  reward_timeout: 0.0
# SB3 DQN hyper-parameters (SB3's names; "timesteps" are the DQN's decisions).
train:
  # Decisions of training.
  total_timesteps: 100000
  # Adam learning rate.
  learning_rate: 0.0005
  # Replay buffer size.
  buffer_size: 50000
  # Transitions before learning starts.
  learning_starts: 1000
  # Minibatch size.
  batch_size: 64
  # Discount per decision.
  gamma: 0.95
  # A gradient step every train_freq decisions.
  train_freq: 4
  # Target network update interval.
  target_update_interval: 1000
  # Fraction of training over which exploration decays.
  exploration_fraction: 0.3
  # Final exploration epsilon.
  exploration_final_eps: 0.05
  # Evaluate every this many decisions (EvalCallback).
  eval_freq: 5000
  # Episodes per evaluation.
  eval_episodes: 20
# Extra folder searched first for the model.
model_dir: null
# Train the model when no file has its key (false: refuse instead).
train_if_missing: true
# A saved model's path (a .pt with its .json sidecar, as `python -m sabench.train` saves them):
# its settings win over this file's defaults and are recorded; null: found by the config's key.
model: null
# What is marked in the window for x-agents: distribution (each hidden one's most likely cell)
# or region (every cell of its calibrated region, and each x-agent's next-move region). Not
# part of the model's key.
belief: distribution
# Risk budget delta: the argmax over the moves whose predicted collision probability is within
# it (the least risky move when none is). null: no budget. Not part of the model's key.
max_risk: null
# Subtracted from a move's q-value per decision of the episode already taken on the cell it leads
# to, so that a loop in front of an agent (two steps back and forth) is left; 0: off, the
# network's argmax. Not part of the model's key. With 1 and the model trained among 8 o-agents
# (n_oagents=8, n_xagents=4), every o-agent arrived in all 500 episodes of the team preset at
# m = 8 (seed 0; 0.990 on seed 1), against 0.914 (0.938) with 0 and the single-o-agent model;
# 0.3 gave 0.990 and 3 gave 0.960 (seed 0).
revisit_cost: 0.0
