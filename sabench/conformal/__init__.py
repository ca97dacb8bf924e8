"""Calibrated prediction regions per horizon (docs/model.md, "Prediction regions").

- :mod:`~sabench.conformal.scores`: randomized conformity scores of a cell distribution and the
  regions they define;
- :mod:`~sabench.conformal.anchors`: calibration anchors drawn as the loop draws them (a step of
  the walk, the run's gap model, one per track-length bin) and their scores;
- :mod:`~sabench.conformal.calibration`: an estimator's scores on a calibration split, saved
  beside its model and found again by key (import it as a module: it needs the model store);
- :mod:`~sabench.conformal.mondrian`: thresholds per (horizon, track-length bin), with the
  pooled fallback;
- :mod:`~sabench.conformal.adaptive`: the online adaptive variant for distribution shift;
- :mod:`~sabench.conformal.regions`: the regions handed to the controller in the loop;
- :mod:`~sabench.conformal.inloop`: their coverage in the loop (``coverage_inloop.csv``);
- :mod:`~sabench.conformal.study`, :mod:`~sabench.conformal.intervals`: their coverage in the
  horizon study, with intervals that include the calibration draw;
- :mod:`~sabench.conformal.settings`: the ``conformal`` config block.
"""

from sabench.conformal.adaptive import AdaptiveLevels
from sabench.conformal.scores import MAX_SCORE, Ranking, conformal_quantile, min_calibration
from sabench.conformal.settings import METHODS, CalibrationWorld, ConformalConfig

__all__ = [
    "MAX_SCORE",
    "METHODS",
    "AdaptiveLevels",
    "CalibrationWorld",
    "ConformalConfig",
    "Ranking",
    "conformal_quantile",
    "min_calibration",
]
