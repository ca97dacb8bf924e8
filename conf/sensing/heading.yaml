# A rectangle ahead of the o-agent's planned move: r_max cells ahead, `back` behind, `side` to
# either side, cut to Manhattan distance r_max with shape diamond (cheaper than the square of the
# same reach). Schema: sabench.sensing.HeadingSensingConfig.
defaults:
  - base_heading

# Registry key (sabench/sensing/__init__.py).
name: heading
# Cells scanned ahead; null means the top-level radius.
r_max: null
# Cells scanned behind the o-agent.
back: 1
# Cells scanned to either side.
side: 2
# Window shape: diamond (the rectangle cut to Manhattan distance r_max), or square.
shape: diamond
