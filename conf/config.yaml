# One job of `python -m sabench.run`; sweep any key with `-m key=a,b,c`.
# Schema: sabench.config.RunConfig (types and unknown keys are checked against it).
defaults:
  - base_config
  # The world: obstacles, x-agents, rewards (conf/env/).
  - env: grid
  # Who decides when an x-agent is observed or estimated (conf/controller/).
  - controller: game
  # What the o-agent believes about a hidden x-agent (conf/estimator/).
  - estimator: gru
  # Which window the o-agent scans at each step (conf/sensing/); fixed: the whole radius.
  - sensing: fixed
  # With several o-agents (env.n_oagents): whether they pool their detections (conf/perception/).
  - perception: independent
  - _self_
  # A sensing regime: radius, sensing and the env's sensor keys at once (conf/regime/); none by
  # default (then those keys are as set here and in conf/env/grid.yaml).
  - regime: null
  # A preset sweep that reproduces one of the paper's figures (conf/experiment/); none by default.
  - experiment: null

# navigate: episodes of the o-agent; horizon: each estimator's accuracy and risk per horizon.
task: navigate
# Master seed: episode i of seed s is the same world for every controller, estimator and radius.
seed: 0
# Episodes per job.
episodes: 100
# Grid side L (cells); the default max_steps is 4 * size (docs/model.md).
size: 15
# Observation radius r: the o-agent sees the (2r+1) x (2r+1) window around it; 0 = blind.
radius: 3
# Steps after the last sighting during which the estimator's prediction is acted on: an integer,
# or auto (from the estimator's calibration; metadata.json records the value and its source).
trust_horizon: 7
# Also write steps.csv (one row per step: branch, action, collisions).
record_steps: false
# torch threads per job (set and recorded in metadata.json).
torch_threads: 1
# Progress bar over episodes (shown only on a terminal).
progress: true
# Write episodes.csv.xz instead of episodes.csv: xz, timings to 4 significant digits (baselines use it).
compress: false
# What a navigation job returns for Hydra's sweepers (hydra/sweeper=optuna) to minimise: an
# episodes.csv column averaged over the job, or a weighted sum such as collisions_agent+0.01*steps.
objective: null

# The horizon study (task=horizon), on held-out x-agent trajectories of the test split.
horizon_study:
  # Held-out trajectories, the same for every estimator.
  episodes: 100
  # Steps per trajectory; null means 4 * size.
  length: null
  # Score the rollout in use every this many steps (1: every step). The rollout is requested at
  # every step regardless, as in navigation; must share no factor with estimator.update_every.
  anchor_every: 1
  # Observations before the first rollout request (and the first anchor).
  min_history: 4
  # Gaps as the loop makes them: the x-agent is sensed every scan_every steps, each time
  # seen with detect_prob; the rollout is then requested at the sightings and every later
  # step is scored, seen or not (1 and 1.0: every step seen).
  scan_every: 1
  detect_prob: 1.0

# Risk R(h) = sum_i P(E_i) S(E_i) over the events hit / near / miss (docs/model.md "Risk").
risk:
  # Severities of hit (predicted cell right), near (within near_distance) and miss.
  severities: [0.0, 0.5, 1.0]
  # Largest Manhattan distance that counts as near.
  near_distance: 1
  # R_max: h* is the last horizon h with R(h') <= R_max for every h' <= h.
  threshold: 0.3
  # Thresholds the report shows h* for.
  thresholds: [0.1, 0.2, 0.3, 0.5]
  # In the loop, an estimate flagged a cell when it gave it at least this probability.
  flag_prob: 0.1

# Calibrated prediction regions per horizon (docs/model.md "Prediction regions").
conformal:
  # Miscoverage: each horizon's region holds the true cell with probability 1 - alpha.
  alpha: 0.1
  # Regions in the loop (controller.belief=region): split (calibrated thresholds per horizon
  # and track-length bin) or adaptive (each one's level updated online from the errors revealed
  # h steps later).
  method: split
  # Calibration trajectories: a split of their own, disjoint from training and test, seen
  # through the run's gaps (sensing.k of sensing=periodic, env.detect_prob); one anchor per
  # track-length bin (1, 2, 3, 4-7, 8+ sightings) each.
  calibration_episodes: 2000
  # Seed of the calibration trajectories.
  seed: 0
  # Step size of the adaptive method.
  gamma: 0.005
  # Make a missing calibration on demand (false: refuse; `python -m sabench.train` makes one).
  calibrate_if_missing: true
  # The calibration world; a run in another (env.*) tests the calibration under shift.
  data:
    # Grid side; null means the run's size.
    size: null
    obstacle_density: 0.1
    epsilon: 0.1
    xagent_policy: epsilon_shortest

hydra:
  job:
    # Jobs keep the launch directory; run.py passes the job folder down explicitly.
    chdir: false
    config:
      override_dirname:
        kv_sep: "="
        item_sep: ","
        # Keys that do not change results stay out of the folder names.
        exclude_keys: [progress, compress, objective]
  run:
    # A single run.
    dir: outputs/run/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    # A multirun (-m): one subfolder per job, named from its overrides (radius=3,size=20).
    dir: outputs/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${sabench_job_dir:${hydra.job.override_dirname}}
