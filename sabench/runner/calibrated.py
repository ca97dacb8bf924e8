"""What a navigation job builds from the estimator's calibration: the regions of
``controller.belief=region`` (and the tally of their coverage in the loop) and the risk of
``sensing=risk`` (made first if missing)."""

from __future__ import annotations

from typing import Any

from sabench.config import RunConfig


def sensing_policy(cfg: RunConfig, estimator: Any, radius: int) -> Any:
    """The run's sensing policy (``fixed`` too: every policy goes through the same filter,
    :mod:`sabench.runner.scan`).

    ``sensing=risk`` reads the prediction risk per age from the estimator's calibration (made
    first if missing); without an estimator every tracked x-agent counts as risky.
    """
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


def coverage_tally(cfg: RunConfig, agent: Any) -> Any:
    """The tally of ``coverage_inloop.csv`` (:mod:`sabench.conformal.inloop`) for an agent that
    hands regions over (``controller.belief=region``); None otherwise."""
    if getattr(agent, "regions", None) is None:
        return None
    from sabench.conformal.inloop import InloopCoverage

    c = cfg.conformal
    return InloopCoverage(cfg.estimator.name, c.method, c.alpha)


def regions_record(agent: Any) -> dict[str, Any] | None:
    """What metadata.json records of the regions an agent hands over (None: it hands none):
    the calibration, its gap model and the thresholds per (track-length bin, horizon)."""
    regions = getattr(agent, "regions", None)
    if regions is None:
        return None
    from sabench.conformal.mondrian import BIN_LABELS

    cal = regions.calibration
    q = cal.thresholds(regions.alpha, loop=True)
    return {
        "calibration": cal.key,
        "calibration_path": str(cal.path) if cal.path else None,
        "gaps": cal.spec.get("gaps"),
        "method": regions.method,
        "alpha": regions.alpha,
        "rows": [*BIN_LABELS[: q.shape[0] - 1], "pooled"],
        "thresholds_split": q.tolist(),
    }
