# stable-baselines3 PPO (MlpPolicy), one policy shared by every o-agent, trained on the
# many-o-agent world through SuperSuit; it decides every step from the o-agent's own window and
# uses no beliefs, so it runs with estimator=none only. Schema:
# sabench.controllers.ppo_team.PPOTeamConfig. One model per radius, found by a hash of the keys
# below (all but model_dir, train_if_missing and model) and the radius, in baselines/models, then
# outputs/models; a missing one is trained on demand (`python -m sabench.train
# controller=ppo_team estimator=none` trains it ahead).
defaults:
  - base_ppo_team

# Registry key (sabench/controllers/__init__.py).
name: ppo_team
# Seed of the model (SB3 seed=), of its training worlds and of its evaluation worlds.
train_seed: 0
# Hidden layers of the actor and of the critic (each its own, tanh).
net_arch: [128, 128]
# Also hand the policy the window of the step before (two frames: which way the agents in
# sight move).
previous_window: true
# Also hand the policy the shortest path's next move on the static map (one-hot), from the
# briefing every o-agent gets.
planned_move: true
# The world the policy is trained in (the radius is the run's).
env:
  # Grid side of training worlds.
  size: 15
  # Obstacle density.
  obstacle_density: 0.1
  # Number of x-agents.
  n_xagents: 4
  # Number of o-agents per training world; every one is a slot of the shared policy.
  n_oagents: 8
  # x-agent epsilon.
  epsilon: 0.1
  # x-agent behaviour.
  xagent_policy: epsilon_shortest
  # Each o-agent's reward: per step of shortest-path distance gained,
  reward_progress: 1.0
  # the cost of every step,
  reward_step: 0.1
  # the cost of every collision (x-agent, o-agent, wall or obstacle),
  reward_collision: 20.0
  # and the bonus for reaching the goal (twice the single-agent env's: with 10, the held-out
  # csr of training fell from 0.95 to 0.91 over the first 1M agent-steps as its episodes grew
  # from 22 to 28 steps; with 20 it stayed within 0.92-1.0 over 2.4M).
  reward_goal: 20.0
# SB3 PPO hyper-parameters (SB3's names; a timestep is one step of one o-agent slot).
train:
  # Agent-steps of training.
  total_timesteps: 2400000
  # Adam learning rate.
  learning_rate: 0.0003
  # Steps per slot between two updates (a rollout: n_steps * n_envs * env.n_oagents samples).
  n_steps: 128
  # Minibatch size.
  batch_size: 1024
  # Passes over each rollout.
  n_epochs: 4
  # Discount per step.
  gamma: 0.98
  # GAE lambda.
  gae_lambda: 0.95
  # PPO's clip range.
  clip_range: 0.2
  # Entropy bonus coefficient.
  ent_coef: 0.01
  # Value loss coefficient.
  vf_coef: 0.5
  # Gradient norm clip.
  max_grad_norm: 0.5
  # Copies of the training world stepped together (in this process).
  n_envs: 4
  # Evaluate every this many agent-steps (team episodes, the numpy actor; 0: only at the end).
  eval_freq: 400000
  # Team episodes per evaluation.
  eval_episodes: 100
  # Keep the evaluated policy with the highest csr (then the fewest collisions), not the last
  # one (false: the last).
  keep_best: true
# Extra folder searched first for the model.
model_dir: null
# Train the model when no file has its key (false: refuse instead).
train_if_missing: true
# A saved model's path (a .pt with its .json sidecar, as `python -m sabench.train` saves them):
# its settings win over this file's defaults and are recorded; null: found by the config's key.
model: null
