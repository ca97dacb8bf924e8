# The paper's grid world (docs/model.md, "World", "x-agents"); size and radius are top-level keys.
# Schema: sabench.config.EnvConfig.
defaults:
  - base_grid

# Fraction of cells that are static obstacles, in [0, 1).
obstacle_density: 0.1
# Number of x-agents (the paper studies 1).
n_xagents: 1
# Probability of a random legal move instead of the x-agent's policy move.
epsilon: 0.1
# Step limit; null means 4 * size.
max_steps: null
# x-agent behaviour: epsilon_shortest (the default, docs/model.md), patrol or random_walk.
xagent_policy: epsilon_shortest
# Reward per step of shortest-path distance gained.
reward_progress: 1.0
# Cost of every step.
reward_step: 0.1
# Cost of every collision (the paper's chi).
reward_collision: 10.0
# Bonus for reaching the goal.
reward_goal: 10.0
# Imperfect sensors (default off). A visible x-agent is detected with this probability per step.
detect_prob: 1.0
# A detection is reported in a random free neighbouring cell with this probability.
position_noise: 0.0
# Detections arrive this many steps late.
sensing_delay: 0
# Give the o-agent a fifth action, 4 = stay in place (POGEMA's idle action; the x-agents never
# stay). false: the paper's four moves. With controller.max_risk the shield may then wait.
stay_action: false
# Number of o-agents, each with its own start, goal, controller and estimator (1: the paper's).
n_oagents: 1
# When two o-agents collide (many o-agents only): meet, when they come together (end a step on
# a cell they did not share before it, or swap cells); every_step, each step they share a cell
# (a shared ride then collides again every step: the rule of the results before 2026-12-20).
oagent_conflicts: meet
