"""The grid world (``sabench/GridWorld-v0``), its maps, line of sight and x-agent behaviours."""

from __future__ import annotations

import gymnasium as gym

from sabench.envs.grid import COLLISION_KINDS, GridWorldEnv, check_env_args, check_sensor_args
from sabench.envs.maps import GridMap, NextHopField, World, draw_world
from sabench.envs.xagents import XAGENT_POLICIES

ENV_ID = "sabench/GridWorld-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="sabench.envs.grid:GridWorldEnv")

__all__ = [
    "COLLISION_KINDS",
    "ENV_ID",
    "XAGENT_POLICIES",
    "GridMap",
    "GridWorldEnv",
    "NextHopField",
    "World",
    "check_env_args",
    "check_sensor_args",
    "draw_world",
]
