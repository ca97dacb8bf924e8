# A window (diamond or square) whose radius follows the risk of what is tracked: r_max when a belief flags a cell
# within `reach` of the o-agent or its prediction risk exceeds R_max (risk.threshold, from the
# estimator's calibration), r_track while something is tracked, else r_min widened with the time
# since anything was sensed. Schema: sabench.sensing.RiskSensingConfig.
defaults:
  - base_risk

# Registry key (sabench/sensing/__init__.py).
name: risk
# Largest radius the policy may use; null means the top-level radius.
r_max: null
# Radius with nothing tracked: 0 is blind until the window widens (grow_every), so the policy
# adapts at every r_max >= 1 (an r_min of 2 made risk at r_max <= 2 the plain diamond).
r_min: 0
# Radius while something is tracked but nothing is dangerous; null means r_max.
r_track: null
# Steps within which a flagged predicted cell (risk.flag_prob) counts as near the o-agent.
reach: 2
# Steps after a sighting during which an x-agent counts as tracked.
hold: 3
# Widen by one every this many steps since anything was sensed (0: never).
grow_every: 4
# Window shape: diamond (the Manhattan ball of the radius), or square.
shape: diamond
