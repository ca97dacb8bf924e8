# The square of radius r_max every k steps (steps 0, k, 2k, ...), blind in between.
# Schema: sabench.sensing.PeriodicSensingConfig.
defaults:
  - base_periodic

# Registry key (sabench/sensing/__init__.py).
name: periodic
# Largest radius the policy may use; null means the top-level radius.
r_max: null
# Steps between two scans.
k: 2
