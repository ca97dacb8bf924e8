# The square of radius r_max around the o-agent every step (the paper's fixed radius).
# Schema: sabench.sensing.FixedSensingConfig.
defaults:
  - base_fixed

# Registry key (sabench/sensing/__init__.py).
name: fixed
# Largest radius the policy may use; null means the top-level radius.
r_max: null
