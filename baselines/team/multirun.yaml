hydra:
  run:
    dir: outputs/run/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: /tmp/team_run/team
    subdir: ${sabench_job_dir:${hydra.job.override_dirname}}
  launcher:
    _target_: hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher
    n_jobs: -1
    backend: null
    prefer: processes
    require: null
    verbose: 0
    timeout: null
    pre_dispatch: 2*n_jobs
    batch_size: auto
    temp_folder: null
    max_nbytes: null
    mmap_mode: r
  sweeper:
    _target_: hydra._internal.core_plugins.basic_sweeper.BasicSweeper
    max_batch_size: null
    params:
      env.n_oagents: 1,2,4,8
      perception: independent,shared
      controller: game,dijkstra
  help:
    app_name: ${hydra.job.name}
    header: '${hydra.help.app_name} is powered by Hydra.

      '
    footer: 'Powered by Hydra (https://hydra.cc)

      Use --hydra-help to view Hydra specific help

      '
    template: '${hydra.help.header}

      == Configuration groups ==

      Compose your configuration from those groups (group=option)


      $APP_CONFIG_GROUPS


      == Config ==

      Override anything in the config (foo.bar=value)


      $CONFIG


      ${hydra.help.footer}

      '
  hydra_help:
    template: 'Hydra (${hydra.runtime.version})

      See https://hydra.cc for more info.


      == Flags ==

      $FLAGS_HELP


      == Configuration groups ==

      Compose your configuration from those groups (For example, append hydra/job_logging=disabled
      to command line)


      $HYDRA_CONFIG_GROUPS


      Use ''--cfg hydra'' to Show the Hydra config.

      '
    hydra_help: ???
  hydra_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][HYDRA] %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
    root:
      level: INFO
      handlers:
      - console
    loggers:
      logging_example:
        level: DEBUG
    disable_existing_loggers: false
  job_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
      file:
        class: logging.FileHandler
        formatter: simple
        filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
    root:
      level: INFO
      handlers:
      - console
      - file
    disable_existing_loggers: false
  env: {}
  mode: MULTIRUN
  searchpath: []
  callbacks: {}
  output_subdir: .hydra
  overrides:
    hydra:
    - hydra/launcher=joblib
    - hydra.sweep.dir='/tmp/team_run/team'
    task:
    - experiment=team
    - controller=recurrent_ppo
    - estimator=none
    - compress=true
    - progress=false
  job:
    name: run
    chdir: false
    override_dirname: controller=recurrent_ppo,estimator=none,experiment=team
    id: ???
    num: ???
    config_name: config
    env_set: {}
    env_copy: []
    config:
      override_dirname:
        kv_sep: '='
        item_sep: ','
        exclude_keys:
        - progress
        - compress
        - objective
  runtime:
    version: 1.3.8
    version_base: '1.3'
    cwd: /tmp/team_run
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: /tmp/wt_team2/conf
      schema: file
      provider: main
    - path: ''
      schema: structured
      provider: schema
    output_dir: ???
    choices:
      experiment: team
      regime: null
      perception: independent
      sensing: fixed
      estimator: none
      controller: recurrent_ppo
      env: grid
      hydra/env: default
      hydra/callbacks: null
      hydra/job_logging: default
      hydra/hydra_logging: default
      hydra/hydra_help: default
      hydra/help: default
      hydra/sweeper: basic
      hydra/launcher: joblib
      hydra/output: default
  verbose: false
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
  n_oagents: 1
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
  name: recurrent_ppo
  train_seed: 0
  lstm_hidden_size: 64
  net_arch:
  - 64
  previous_window: false
  planned_move: true
  env:
    size: 15
    obstacle_density: 0.1
    n_xagents: 1
    epsilon: 0.1
    xagent_policy: epsilon_shortest
    detect_prob: ${env.detect_prob}
    position_noise: ${env.position_noise}
    sensing_delay: ${env.sensing_delay}
    sensing_k: ${oc.select:sensing.k,1}
    reward_progress: 1.0
    reward_step: 0.1
    reward_collision: 20.0
    reward_goal: 10.0
  train:
    total_timesteps: 300000
    n_envs: 16
    n_steps: 64
    batch_size: 256
    n_epochs: 4
    learning_rate: 0.0003
    gamma: 0.95
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.01
    vf_coef: 0.5
    max_grad_norm: 0.5
    eval_freq: 20000
    eval_episodes: 50
  model_dir: null
  train_if_missing: true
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
