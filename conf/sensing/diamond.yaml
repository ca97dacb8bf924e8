# The cells within Manhattan distance r_max of the o-agent every step: the cells an x-agent can
# reach the o-agent from within r_max / 2 steps (agents move along the grid's four directions),
# without the square's corners. Schema: sabench.sensing.DiamondSensingConfig.
defaults:
  - base_diamond

# Registry key (sabench/sensing/__init__.py).
name: diamond
# Largest radius the policy may use; null means the top-level radius.
r_max: null
