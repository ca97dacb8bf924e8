# sb3-contrib RecurrentPPO (MlpLstmPolicy): an end-to-end memory policy on the o-agent's own
# observations, handed every step, with no estimator (runs only with estimator=none).
# Schema: sabench.controllers.recurrent_ppo.RecurrentPPOConfig. One model per radius and
# training world, found by a hash of the keys below (all but model_dir and train_if_missing)
# and the radius, in baselines/models, then outputs/models; a missing one is trained on demand.
defaults:
  - base_recurrent_ppo

# Registry key (sabench/controllers/__init__.py).
name: recurrent_ppo
# Seed of the model (SB3 seed=), of its training worlds and of its evaluation worlds.
train_seed: 0
# Units of the LSTM (one layer; the critic has an LSTM of its own of the same size).
lstm_hidden_size: 64
# Hidden layers (tanh) of the actor and of the critic after their LSTMs.
net_arch: [64]
# Add the input's window of the step before (ppo_team's previous_window; the LSTM remembers).
previous_window: false
# Add the one-hot of the shortest path's next move on the static map (ppo_team's planned_move).
planned_move: true
# The world the policy is trained in (the radius is the run's). The sensor keys are the run's,
# so that a regime's run (conf/regime/) asks for the model trained under that regime.
env:
  # Grid side of training worlds (the awareness study's 15; its size-30 runs use this model).
  size: 15
  # Obstacle density.
  obstacle_density: 0.1
  # Number of x-agents.
  n_xagents: 1
  # x-agent epsilon.
  epsilon: 0.1
  # x-agent behaviour.
  xagent_policy: epsilon_shortest
  # Probability that a visible x-agent is detected at a scanned step (the run's).
  detect_prob: ${env.detect_prob}
  # Probability that a detection is reported in a random free neighbour (the run's).
  position_noise: ${env.position_noise}
  # Steps by which detections arrive late (the run's).
  sensing_delay: ${env.sensing_delay}
  # Steps between two scans: sensing=periodic's k, 1 under sensing=fixed (the run's).
  sensing_k: ${oc.select:sensing.k,1}
  # The reward: per step of shortest-path distance gained,
  reward_progress: 1.0
  # the cost of every step,
  reward_step: 0.1
  # the cost of every collision (the DQN's 20, twice the game controller's chi = 10),
  reward_collision: 20.0
  # and the bonus for reaching the goal (GridWorldEnv's reward).
  reward_goal: 10.0
# sb3-contrib RecurrentPPO hyper-parameters (SB3's names; timesteps are env steps over all envs).
train:
  # Env steps of training.
  total_timesteps: 300000
  # Parallel envs (DummyVecEnv, one process).
  n_envs: 16
  # Steps per env per rollout.
  n_steps: 64
  # Minibatch size.
  batch_size: 256
  # Epochs per rollout.
  n_epochs: 4
  # Adam learning rate.
  learning_rate: 0.0003
  # Discount per step.
  gamma: 0.95
  # GAE lambda.
  gae_lambda: 0.95
  # PPO clip range.
  clip_range: 0.2
  # Entropy bonus.
  ent_coef: 0.01
  # Value loss weight.
  vf_coef: 0.5
  # Gradient clipping.
  max_grad_norm: 0.5
  # Evaluate every this many env steps (EvalCallback).
  eval_freq: 20000
  # Episodes per evaluation.
  eval_episodes: 50
# Extra folder searched first for the model.
model_dir: null
# Train the model when no file has its key (false: refuse instead).
train_if_missing: true
