# Bayesian inference of the x-agent's goal on the known map, and its posterior predictive.
# Schema: sabench.estimators.goal.GoalConfig.
defaults:
  - base_goal

# Registry key (sabench/estimators/__init__.py).
name: goal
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
# The x-agents' probability of a random legal move, in [0, 1] (known; never read from the env),
# or null: inferred per episode with the goal (a posterior over a grid of values).
epsilon: null
# Beta prior [a0, b0] of an inferred epsilon: pseudo-counts of random and shortest-path moves
# (mean 0.1, worth 10 moves).
epsilon_prior: [1.0, 9.0]
# Values an inferred epsilon takes, evenly spaced on [0, 1] (11: 0, 0.1, ..., 1).
epsilon_grid: 11
# Next hops of the likelihood: exact (the map's tie-broken field of every goal: one BFS per free
# cell), relaxed (distances: any shortest-path move, 1 - epsilon shared among them) or auto.
hops: auto
# With hops=auto: exact hops on maps of at most this many free cells (L = 40 at density 0.1).
exact_max_free: 1500
# Share of the goal posterior a rollout keeps (most probable goals first), in (0, 1];
# null: 1 (every goal, exact) with exact hops, 0.95 with relaxed hops.
goal_mass: null
# Most goals a rollout keeps; null: all with exact hops, 256 with relaxed hops.
max_goals: null
# With relaxed hops: the likelihood of the goals whose field a rollout built (the most probable
# ones) uses their exact next hop, distances only for the others.
cached_hops: true
