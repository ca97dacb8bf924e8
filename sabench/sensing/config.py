"""Schemas of the ``sensing`` config group (``conf/sensing/<name>.yaml``)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from sabench.errors import ConfigError
from sabench.estimators.settings import check_int
from sabench.sensing.policies import (
    SHAPES,
    DiamondSensing,
    FixedSensing,
    HeadingSensing,
    PeriodicSensing,
    RiskSensing,
    SensingPolicy,
)


@dataclass
class FixedSensingConfig:
    """Schema of ``conf/sensing/fixed.yaml``: the square of radius ``r_max`` every step."""

    #: Registry key.
    name: str = "fixed"
    #: Largest radius the policy may use; null means the top-level ``radius``.
    r_max: int | None = None

    def radius(self, radius: int) -> int:
        """The largest radius, with ``r_max`` null read as ``radius``."""
        return radius if self.r_max is None else self.r_max

    def validate(self, radius: int) -> None:
        """Check the ranges (``radius``: the run's).

        Raises:
            ConfigError: naming the key, the value and the rule.
        """
        if self.r_max is not None:
            check_int("sensing.r_max", self.r_max, 0)

    def params(self) -> dict[str, Any]:
        """Every parameter of the policy as ``sensing_<key>`` columns (``r_max`` is ``radius``)."""
        return {f"sensing_{k}": v for k, v in asdict(self).items() if k not in ("name", "r_max")}

    def build(self, radius: int, **context: Any) -> SensingPolicy:
        """The policy for the run's ``radius`` (fixed too goes through the runner's window
        filter: the same path as every policy)."""
        return FixedSensing(self.radius(radius))


def check_shape(shape: str) -> None:
    """Raise :class:`ConfigError` unless ``sensing.shape`` is one of :data:`SHAPES`."""
    if shape not in SHAPES:
        raise ConfigError(f"'sensing.shape' must be one of {', '.join(SHAPES)} (got {shape!r})")


@dataclass
class DiamondSensingConfig(FixedSensingConfig):
    """Schema of ``conf/sensing/diamond.yaml``: the Manhattan ball of radius ``r_max``."""

    name: str = "diamond"

    def build(self, radius: int, **context: Any) -> SensingPolicy:
        return DiamondSensing(self.radius(radius))


@dataclass
class PeriodicSensingConfig(FixedSensingConfig):
    """Schema of ``conf/sensing/periodic.yaml``: radius ``r_max`` every ``k`` steps."""

    name: str = "periodic"
    #: Steps between two scans (1: every step, as fixed).
    k: int = 2

    def validate(self, radius: int) -> None:
        super().validate(radius)
        check_int("sensing.k", self.k, 1)

    def build(self, radius: int, **context: Any) -> SensingPolicy:
        return PeriodicSensing(self.radius(radius), self.k)


@dataclass
class RiskSensingConfig(FixedSensingConfig):
    """Schema of ``conf/sensing/risk.yaml`` (rule in :class:`~sabench.sensing.RiskSensing`)."""

    name: str = "risk"
    #: Radius with nothing tracked (0: blind until the window widens, ``grow_every``), so the
    #: policy adapts at every ``r_max`` >= 1.
    r_min: int = 0
    #: Radius while something is tracked but nothing is dangerous; null: r_max.
    r_track: int | None = None
    #: Steps within which a flagged predicted cell counts as near the o-agent.
    reach: int = 2
    #: Steps after a sighting during which an x-agent counts as tracked.
    hold: int = 3
    #: Widen by one every this many steps since anything was sensed (0: never).
    grow_every: int = 4
    #: Window shape: diamond (the Manhattan ball of the radius), or square.
    shape: str = "diamond"

    def validate(self, radius: int) -> None:
        super().validate(radius)
        check_shape(self.shape)
        r_max = self.radius(radius)
        check_int("sensing.r_min", self.r_min, 0)
        if self.r_min > r_max:
            raise ConfigError(
                f"'sensing.r_min' must be <= sensing.r_max ({r_max}) (got {self.r_min})"
            )
        r_min = self.r_min
        if self.r_track is not None:
            check_int("sensing.r_track", self.r_track, 0)
            if not r_min <= self.r_track <= r_max:
                raise ConfigError(
                    f"'sensing.r_track' must be in [sensing.r_min, sensing.r_max] = "
                    f"[{r_min}, {r_max}] (got {self.r_track})"
                )
        check_int("sensing.reach", self.reach, 0)
        check_int("sensing.hold", self.hold, 0)
        check_int("sensing.grow_every", self.grow_every, 0)

    def build(self, radius: int, **context: Any) -> SensingPolicy:
        r_max = self.radius(radius)
        return RiskSensing(
            r_max,
            self.r_min,
            r_max if self.r_track is None else self.r_track,
            self.reach,
            float(context.get("flag_prob", 0.1)),
            self.hold,
            self.grow_every,
            context.get("risk_by_age"),
            float(context.get("r_risk", 0.3)),
            self.shape,
        )


@dataclass
class HeadingSensingConfig(FixedSensingConfig):
    """Schema of ``conf/sensing/heading.yaml``: ``r_max`` ahead of the planned move."""

    name: str = "heading"
    #: Cells scanned behind the o-agent.
    back: int = 1
    #: Cells scanned to either side.
    side: int = 2
    #: Window shape: diamond (the rectangle cut to Manhattan distance r_max), or square.
    shape: str = "diamond"

    def validate(self, radius: int) -> None:
        super().validate(radius)
        check_int("sensing.back", self.back, 0)
        check_int("sensing.side", self.side, 0)
        check_shape(self.shape)

    def build(self, radius: int, **context: Any) -> SensingPolicy:
        return HeadingSensing(self.radius(radius), self.back, self.side, self.shape)


#: Option name -> schema.
SENSING: dict[str, type] = {
    "fixed": FixedSensingConfig,
    "periodic": PeriodicSensingConfig,
    "risk": RiskSensingConfig,
    "heading": HeadingSensingConfig,
    "diamond": DiamondSensingConfig,
}
#: Every policy's parameter columns of episodes.csv (empty where a policy has no such key), so
#: the episodes of every policy share one schema and two settings never share a row label.
PARAM_COLUMNS: tuple[str, ...] = tuple(
    dict.fromkeys(c for schema in SENSING.values() for c in schema().params())
)


def param_columns(cfg: FixedSensingConfig | None) -> dict[str, Any]:
    """:data:`PARAM_COLUMNS` with ``cfg``'s values (None where it has no such key)."""
    own = cfg.params() if cfg is not None else {}
    return {c: own.get(c) for c in PARAM_COLUMNS}
