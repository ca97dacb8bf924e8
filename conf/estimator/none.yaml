# No estimator: a hidden x-agent is forgotten at once and the flow never estimates.
# Schema: sabench.estimators.none.NoneConfig.
defaults:
  - base_none

# Registry key (sabench/estimators/__init__.py).
name: none
