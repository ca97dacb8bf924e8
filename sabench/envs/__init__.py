"""The grid world (``sabench/GridWorld-v0``), its maps, line of sight and x-agent behaviours.

Importing this package registers ``sabench/GridWorld-v0`` by its entry point string, and loads
none of its modules: :mod:`sabench.envs.maps` and :mod:`sabench.envs.grid` (scipy's sparse
graphs) are imported on the first use of a name below, so a command can check its config before
paying for them.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

import gymnasium as gym

if TYPE_CHECKING:
    from sabench.envs.grid import (
        COLLISION_KINDS,
        GridWorldEnv,
        check_env_args,
        check_sensor_args,
        check_stay_action,
    )
    from sabench.envs.maps import GridMap, NextHopField, World, draw_world
    from sabench.envs.xagents import XAGENT_POLICIES

ENV_ID = "sabench/GridWorld-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="sabench.envs.grid:GridWorldEnv")

#: Each public name -> the module that defines it (imported when the name is first asked for).
_LAZY: dict[str, str] = {
    "COLLISION_KINDS": "sabench.envs.grid",
    "GridWorldEnv": "sabench.envs.grid",
    "check_env_args": "sabench.envs.grid",
    "check_sensor_args": "sabench.envs.grid",
    "check_stay_action": "sabench.envs.grid",
    "GridMap": "sabench.envs.maps",
    "NextHopField": "sabench.envs.maps",
    "World": "sabench.envs.maps",
    "draw_world": "sabench.envs.maps",
    "XAGENT_POLICIES": "sabench.envs.xagents",
}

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
    "check_stay_action",
    "draw_world",
]


def __getattr__(name: str) -> Any:
    """``sabench.envs.GridWorldEnv`` and the other names of ``__all__``, imported on first use."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
