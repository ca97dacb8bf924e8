# Game-theoretic: maximise u_o = -delta_d - chi * phi_col over the four moves (paper eq. 9).
# Schema: sabench.controllers.game.GameConfig.
defaults:
  - base_game

# Registry key (sabench/controllers/__init__.py).
name: game
# chi: weight of the predicted collision probability against one step of distance.
chi: 10.0
# What phi_col weighs: distribution (the estimator's prediction) or region (every cell of its
# calibrated prediction region counted as occupied; conformal.alpha sets the level).
belief: distribution
# Risk budget delta: a move whose predicted collision probability (phi_col) exceeds it is
# excluded; when every move does, the least risky is taken (a forced step). null: no budget.
max_risk: null
