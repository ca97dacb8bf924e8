"""What a navigation job builds from the estimator's calibration: the regions of
``controller.belief=region`` and the risk of ``sensing=risk`` (made first if missing)."""

from __future__ import annotations

from typing import Any

from sabench.config import RunConfig


def sensing_policy(cfg: RunConfig, estimator: Any, radius: int) -> Any:
    """The run's sensing policy; None for ``fixed`` at the env's radius (nothing to filter).

    ``sensing=risk`` reads the prediction risk per age from the estimator's calibration (made
    first if missing); without an estimator every tracked x-agent counts as risky.
    """
    if cfg.sensing.name == "fixed":
        return None
    context: dict[str, Any] = {"flag_prob": cfg.risk.flag_prob, "r_risk": cfg.risk.threshold}
    if cfg.sensing.name == "risk" and cfg.estimator.name != "none":
        from sabench.conformal.calibration import obtain_for

        calibration = obtain_for(cfg, estimator)
        context["risk_by_age"] = calibration.risk(cfg.risk.model())
    return cfg.sensing.build(radius, **context)


def region_beliefs(cfg: RunConfig, estimator: Any) -> Any:
    """The calibrated regions of ``controller.belief=region`` (None under ``distribution``).

    The estimator's calibration is loaded, or made first (with ``estimator``) if missing.
    """
    if getattr(cfg.controller, "belief", "distribution") != "region":
        return None
    from sabench.conformal.calibration import obtain_for
    from sabench.conformal.regions import RegionBeliefs

    calibration = obtain_for(cfg, estimator)
    c = cfg.conformal
    return RegionBeliefs(calibration, c.alpha, c.method, c.gamma)
