"""Controllers of the o-agent and the decision flow that chooses between them.

:data:`CONTROLLERS` is the one registry: the key is the option of the ``controller`` config group
(``conf/controller/<key>.yaml``), the value the schema dataclass whose ``build()`` makes it.
"""

from __future__ import annotations

from sabench.controllers.base import (
    Briefing,
    Controller,
    ControllerConfig,
    FlowSettings,
    Percept,
    XAgentBelief,
)
from sabench.controllers.dijkstra import DijkstraConfig, DijkstraController
from sabench.controllers.dqn import DQNConfig, DQNController
from sabench.controllers.flow import BRANCH_NAMES, Branch, SituationalAgent
from sabench.controllers.game import GameConfig, GameController
from sabench.controllers.ppo_team import PPOTeamConfig, PPOTeamController
from sabench.controllers.recurrent_ppo import RecurrentPPOConfig, RecurrentPPOController

#: Option name -> config schema (a dataclass with ``validate()`` and ``build(radius, flow)``).
CONTROLLERS: dict[str, type] = {
    "dijkstra": DijkstraConfig,
    "game": GameConfig,
    "dqn": DQNConfig,
    "ppo_team": PPOTeamConfig,
}
CONTROLLERS["recurrent_ppo"] = RecurrentPPOConfig

__all__ = [
    "BRANCH_NAMES",
    "CONTROLLERS",
    "Branch",
    "Briefing",
    "Controller",
    "ControllerConfig",
    "DQNConfig",
    "DQNController",
    "DijkstraConfig",
    "DijkstraController",
    "FlowSettings",
    "GameConfig",
    "GameController",
    "PPOTeamConfig",
    "PPOTeamController",
    "Percept",
    "RecurrentPPOConfig",
    "RecurrentPPOController",
    "SituationalAgent",
    "XAgentBelief",
]
