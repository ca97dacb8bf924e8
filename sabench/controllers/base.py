"""The controller interface (what the o-agent knows when it decides: :mod:`sabench.percept`)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, ClassVar, Protocol

from sabench.envs.maps import NextHopField
from sabench.percept import Briefing, Percept, XAgentBelief
from sabench.types import KEY_NEUTRAL_KEYS

__all__ = [
    "BELIEFS",
    "Briefing",
    "Controller",
    "ControllerConfig",
    "FlowSettings",
    "Percept",
    "XAgentBelief",
    "check_belief",
]


#: Values of ``controller.belief``: what the controller weighs for an x-agent's cells.
#: ``distribution``: the estimator's predicted distribution; ``region``: every cell of its
#: calibrated prediction region as possibly occupied (docs/model.md, "Prediction regions").
BELIEFS: tuple[str, ...] = ("distribution", "region")


def check_belief(value: object) -> None:
    """Raise :class:`~sabench.errors.ConfigError` unless ``value`` is one of :data:`BELIEFS`."""
    if value not in BELIEFS:
        from sabench.errors import ConfigError

        raise ConfigError(f"'controller.belief' must be one of {list(BELIEFS)} (got {value!r})")


class Controller(ABC):
    """Chooses the o-agent's action when the decision flow hands it the decision.

    The flow (:class:`sabench.controllers.flow.SituationalAgent`) calls :meth:`act` only in its
    *observed* and *estimating* branches; the *shortest-path* branch reaches only a controller
    with :attr:`every_step`.
    """

    name: ClassVar[str]

    #: A policy that decides every step from the o-agent's own observation (a learned
    #: end-to-end policy: ``ppo_team``, ``recurrent_ppo``): the flow hands it the shortest-path
    #: branch's steps too, so the branch counts still say what was in sight.
    every_step: ClassVar[bool] = False

    @abstractmethod
    def reset(self, briefing: Briefing, path: NextHopField) -> None:
        """Start an episode; ``path`` is the static shortest-path field to the goal."""

    @abstractmethod
    def act(self, percept: Percept, beliefs: Sequence[XAgentBelief]) -> int:
        """The action id (0 up, 1 left, 2 down, 3 right) for this step."""

    def memory_bytes(self) -> int:
        """Bytes of state this controller holds (tables, weights); 0 if none."""
        return 0


@dataclass(frozen=True)
class FlowSettings:
    """What decides which steps the decision flow hands a controller, and with which beliefs.

    A learned controller (the DQN) is trained inside the same flow it decides in, so its model
    depends on these: its key includes them.

    Attributes:
        estimator: The run's estimator config (``estimator=none``: only observed steps).
        trust_horizon: Steps after the last sighting during which the estimate is acted on.
        stay_action: Whether the o-agent may stay in place (``env.stay_action``): the
            controllers' candidate moves are then five. Not part of :meth:`spec` (a DQN's key
            adds it itself, only when true, so that existing keys stay as they are).
    """

    estimator: Any = None
    trust_horizon: int = 0
    stay_action: bool = False

    @property
    def active(self) -> bool:
        """Whether an estimator hands the controller estimating steps too."""
        return self.estimator is not None and getattr(self.estimator, "name", "none") != "none"

    def spec(self) -> dict[str, Any] | None:
        """Everything of the flow that changes what a controller is handed; None without one.

        The estimator's every setting counts (its model's settings, ``horizon``,
        ``update_every``), except where its model is looked for.
        """
        if not self.active:
            return None
        est = {k: v for k, v in asdict(self.estimator).items() if k not in KEY_NEUTRAL_KEYS}
        return {"estimator": est, "trust_horizon": self.trust_horizon}


class ControllerConfig(Protocol):
    """What every schema of the ``controller`` config group provides (a dataclass per option)."""

    #: Registry key (``sabench/controllers/__init__.py``).
    name: str

    def validate(self) -> None:
        """Raise :class:`~sabench.errors.ConfigError` on an out-of-range value."""

    def build(self, radius: int, flow: FlowSettings | None = None) -> Controller:
        """The controller this config describes, for observation radius ``radius``.

        ``flow`` says which steps the decision flow hands it (only a learned controller uses it).
        """
