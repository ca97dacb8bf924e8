"""``estimator=goal``: Bayesian inference of the x-agent's goal on the known map.

The estimator assumes the default x-agent (``epsilon_shortest``, docs/model.md "x-agents") and
infers what it does not know, the goal, from the track of observed cells. Per track it keeps a
posterior ``b(g)`` over the candidate goals (free cells, indexed as ``GridMap.free``):

- **Prior.** On a new track (a first sighting, or a sighting after a gap) ``b`` is uniform over
  the free cells reachable from the observed cell, that cell excluded: an x-agent never stands
  on its goal (it draws the next one on the step it arrives), and a goal it drew has a path.
  What an earlier track of the same x-agent said is forgotten.
- **Update.** On a consecutive observation ``c -> c'`` (one legal move) the likelihood of goal
  ``g`` is ``L(g) = (1 - eps) [c' = next_g(c)] + eps / n_legal(c)``, ``next_g`` being the
  next hop of the map's breadth-first field to ``g`` (``GridMap.field_to(g).pred``, the tie
  rule of the env). Then the mass of ``g = c'`` (the x-agent arrived) moves uniformly to every
  other goal reachable from ``c'``, as the env redraws it, and ``b`` is normalised. A jump
  that is not one legal move (the env makes none) starts a new track.
- **Prediction.** The joint distribution of (cell, goal) is propagated horizon by horizon from
  the last observed cell and the posterior, the mass that arrives at its goal being redrawn the
  same way; the cell distribution of horizon ``h`` is its marginal. With every goal kept this
  is the exact posterior predictive of the model.

**Epsilon.** ``epsilon`` is the model's ``eps`` when given (known; never read from the env).
When null it is inferred with the goal: ``eps`` takes one of ``epsilon_grid`` values evenly
spaced on [0, 1] (default 11: 0, 0.1, ..., 1), a priori with the mass of the value's cell (the
points nearer to it than to its neighbours) under a Beta ``(a0, b0)`` (``epsilon_prior``,
default ``(1, 9)``: mean 0.1, worth 10 moves), and every track holds one goal posterior per
value. A move multiplies the weight of each value by its predictive probability of the move,
``sum_g b_eps(g) L_eps(g)``, so the weights are the exact posterior of ``eps`` on the grid given
every consecutive move seen in the episode (every x-agent and track; reset per episode). A
rollout uses the posterior mean of ``eps`` and the goal posterior averaged over the grid: one
propagation instead of one per value, an approximation of the mixture over ``eps`` that is
exact once the posterior of ``eps`` sits on one value (as it does after a few hundred moves).
The cheaper alternative, an online EM step per move
(``eps <- (a0 + sum_t r_t) / (a0 + b0 + n)``, ``r_t`` the posterior chance that move ``t`` was a
random one), has the true ``eps`` as its fixed point but converges slowly, every past ``r_t``
staying in the average at the ``eps`` it was computed with: on simulated tracks of ``eps = 0.3``
(size 15) it was at 0.20-0.30 after 400 moves and 0.24-0.29 after 3000, the grid at 0.29-0.34
after 400. The grid costs ``epsilon_grid`` times the goal vectors per step until the values the
episode rules out (posterior weight below 1e-15) leave it: at ``L = 100``, 0.42 ms per step
against 0.33 with a known ``eps``.

**Hops: exact or relaxed.** The exact likelihood needs the next hop of every candidate goal at
the observed cell: the breadth-first field of every free cell (one BFS each), built on first
need and kept as the action of each next hop, ``(L*L, n_free)`` int8 (45 KB at ``L = 15``; 2.3
MB and about 50 ms at ``L = 40``; 81 MB and seconds at ``L = 100``). With ``hops = relaxed`` the
likelihood uses distances instead of the tie-broken field: a move ``c -> c'`` is a shortest-path
move towards ``g`` iff ``d(c', g) = d(c, g) - 1``, and ``1 - eps`` is shared among the ``k(g)``
such neighbours of ``c``: ``L(g) = (1 - eps) [d(c', g) = d(c, g) - 1] / k(g) + eps / n_legal``.
Distances from ``c`` to every goal are one BFS from ``c`` (the free cells' graph is symmetric);
the neighbours' follow from it without another search, since on a grid each neighbour ``n`` of
``c`` has ``d(n, g) = d(c, g) - 1`` exactly for the goals ``g`` that the shortest-path DAG from
``c`` reaches through ``n`` (one BFS on that DAG per neighbour, but for the cell the track came
from, known from the last move) and ``d(c, g) + 1`` for the others, so the next step's
distances come from this one's: a full BFS with distances only when a track starts.
With ``cached_hops`` (the default) the goals whose field a rollout built and the cache still
holds (the goals rollouts kept: the most probable ones) use their exact next hop instead, which
restores most of what the tie rule is worth (at ``L = 30``, cell accuracy at ``h = 1`` was 0.810
exact, 0.725 with distances alone, 0.802 with both, on the 100 trajectories of the horizon
study). The
likelihood of a goal thus depends on whether its field was built when the move was seen, which
rollouts decide; the update stays a valid Bayes step under either model of that goal.
``hops = auto`` (the default) is exact when the map has at most ``exact_max_free`` free cells
(1500: ``L = 40`` at density 0.1).

**Goals kept by a rollout.** ``goal_mass`` and ``max_goals`` restrict the rollout to the most
probable goals: in descending posterior order (ties, which abound before a track is informative,
broken by a random order drawn per episode, so that the goals kept are not biased towards the
top rows) until ``goal_mass`` of the mass, at most ``max_goals`` of them, renormalised. The
defaults (null) keep every goal with exact hops (the exact predictive) and 0.95 of the mass, at
most 256 goals, with relaxed hops. With exact hops a rollout always redraws arrivals among every
goal (the goals that cannot be reached within ``H`` steps are merged into classes with the same
next hops on the cells the x-agent may stand on, which is exact). With relaxed hops the kept
goals' fields are built on first use (one BFS each) and cached (least recently used first out,
at most ``4 * max_goals``); the mass that arrives at a goal moves on as an x-agent of unknown
goal, a uniformly random legal move per step (not among the kept goals, which would carry its
old heading on): an approximation, where arrivals within ``H`` steps are rare.

**Other policies.** ``patrol`` and ``random_walk`` x-agents are outside the model; it runs
under them all the same (their moves are legal, so with ``eps > 0`` no likelihood is 0). With a
known ``eps = 0`` a move that no candidate goal explains leaves no mass (rare: the cell moved to
is a candidate goal itself, one step away, unless the posterior gives it nothing): the
posterior then falls back to the prior of a new track at the new cell. An observed cell that is
an obstacle, or a free cell with no free neighbour, has no candidate goal: the x-agent is then
predicted to stay where it was seen, as ``stationary`` does.
"""

from sabench.estimators.goal.config import GoalConfig
from sabench.estimators.goal.estimator import GoalEstimator
from sabench.estimators.goal.state import HOPS, RELAXED_GOAL_MASS, RELAXED_MAX_GOALS

__all__ = ["HOPS", "RELAXED_GOAL_MASS", "RELAXED_MAX_GOALS", "GoalConfig", "GoalEstimator"]
