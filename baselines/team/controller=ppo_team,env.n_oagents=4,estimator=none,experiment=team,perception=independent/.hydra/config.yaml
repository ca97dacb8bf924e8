task: navigate
seed: 0
episodes: 500
size: 15
radius: 3
trust_horizon: 7
record_steps: false
torch_threads: 1
progress: false
compress: true
objective: null
env:
  obstacle_density: 0.1
  n_xagents: 4
  epsilon: 0.1
  max_steps: null
  xagent_policy: epsilon_shortest
  reward_progress: 1.0
  reward_step: 0.1
  reward_collision: 10.0
  reward_goal: 10.0
  detect_prob: 1.0
  position_noise: 0.0
  sensing_delay: 0
  n_oagents: 4
  stay_action: false
  oagent_conflicts: meet
horizon_study:
  episodes: 100
  length: null
  anchor_every: 1
  min_history: 4
  scan_every: 1
  detect_prob: 1.0
risk:
  severities:
  - 0.0
  - 0.5
  - 1.0
  near_distance: 1
  threshold: 0.3
  thresholds:
  - 0.1
  - 0.2
  - 0.3
  - 0.5
  flag_prob: 0.1
conformal:
  alpha: 0.1
  method: split
  calibration_episodes: 2000
  seed: 0
  gamma: 0.005
  calibrate_if_missing: true
  data:
    size: null
    obstacle_density: 0.1
    epsilon: 0.1
    xagent_policy: epsilon_shortest
controller:
  name: ppo_team
  train_seed: 0
  net_arch:
  - 128
  - 128
  previous_window: true
  planned_move: true
  env:
    size: 15
    obstacle_density: 0.1
    n_xagents: 4
    n_oagents: 8
    epsilon: 0.1
    xagent_policy: epsilon_shortest
    reward_progress: 1.0
    reward_step: 0.1
    reward_collision: 20.0
    reward_goal: 20.0
  train:
    total_timesteps: 2400000
    learning_rate: 0.0003
    n_steps: 128
    batch_size: 1024
    n_epochs: 4
    gamma: 0.98
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.01
    vf_coef: 0.5
    max_grad_norm: 0.5
    n_envs: 4
    eval_freq: 400000
    eval_episodes: 100
    keep_best: true
  model_dir: null
  train_if_missing: true
  model: null
estimator:
  name: none
  horizon: 10
  update_every: 1
  track_oagents: true
  max_gap: null
sensing:
  name: fixed
  r_max: null
perception:
  name: independent
