"""The config columns every episode row carries, and which columns of a row are timings."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sabench.sensing import param_columns

#: Columns of episodes.csv that measure time or memory: they vary between identical runs and
#: are left out when two runs are compared for reproducibility.
TIMING_COLUMNS: tuple[str, ...] = (
    "decision_cpu_s",
    "decision_cpu_us_per_step",
    "decision_controller_cpu_s",
    "decision_estimator_cpu_s",
    "env_cpu_s",
    "episode_cpu_s",
    "cpu_percent",
    "rss_mb",
    "rss_peak_mb",
    "wall_s",
)


@dataclass(frozen=True)
class EpisodeLabels:
    """The config columns every episode row carries, so a row stands on its own."""

    controller: str
    estimator: str
    size: int
    radius: int
    n_xagents: int
    obstacle_density: float
    epsilon: float
    xagent_policy: str
    trust_horizon: int
    #: Imperfect sensors (env keys; 1, 0, 0: perfect).
    detect_prob: float = 1.0
    position_noise: float = 0.0
    sensing_delay: int = 0
    #: The sensing policy's name and its ``sensing_*`` parameter columns.
    sensing: str = "fixed"
    sensing_params: tuple[tuple[str, Any], ...] = ()
    #: Many o-agents (env.n_oagents, perception, estimator.track_oagents; 1, independent: one).
    n_oagents: int = 1
    perception: str = "independent"
    perception_range: int | None = None
    perception_budget_cells: int | None = None
    perception_share: str | None = None
    track_oagents: bool = True

    def columns(self) -> dict[str, Any]:
        """The row's config columns, every ``sensing_*`` parameter column included."""
        team = (
            "n_oagents",
            "perception",
            "perception_range",
            "perception_budget_cells",
            "perception_share",
        )
        skip = ("sensing_params", *team, "track_oagents")
        out = {k: v for k, v in self.__dict__.items() if k not in skip}
        out.update(param_columns(None))
        out.update(dict(self.sensing_params))
        for key in (*team, "track_oagents"):
            out[key] = getattr(self, key)
        return out


__all__ = ["TIMING_COLUMNS", "EpisodeLabels"]
