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
  name: dqn
  train_seed: 0
  net_arch:
  - 128
  - 128
  env:
    size: 15
    obstacle_density: 0.1
    n_xagents: 4
    epsilon: 0.1
    xagent_policy: epsilon_shortest
    reward_progress: 1.0
    reward_step: 0.1
    reward_collision: 20.0
    reward_goal: 10.0
    n_oagents: 8
    oagent_conflicts: meet
    reward_timeout: 0.0
  train:
    total_timesteps: 100000
    learning_rate: 0.0005
    buffer_size: 50000
    learning_starts: 1000
    batch_size: 64
    gamma: 0.95
    train_freq: 4
    target_update_interval: 1000
    exploration_fraction: 0.3
    exploration_final_eps: 0.05
    eval_freq: 5000
    eval_episodes: 20
  model_dir: null
  train_if_missing: true
  model: null
  belief: distribution
  max_risk: null
  revisit_cost: 1.0
estimator:
  name: gru
  horizon: 10
  update_every: 1
  track_oagents: true
  max_gap: null
  hidden: 64
  history: 16
  loss: mse
  zeta: 0.0
  delta: 1.0
  lr: 0.003
  batch_size: 128
  max_epochs: 40
  patience: 5
  train_seed: 0
  data:
    size: 15
    obstacle_density: 0.1
    epsilon: 0.1
    xagent_policy: epsilon_shortest
    n_train: 2000
    n_val: 300
    length: 96
    scan_every:
    - 1
    - 2
    - 3
    detect_prob:
    - 1.0
    - 0.8
    - 0.5
    hide_prob: 0.05
    hide_max: 10
  model_dir: null
  train_if_missing: true
  model: null
sensing:
  name: fixed
  r_max: null
perception:
  name: independent
