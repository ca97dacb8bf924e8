"""sabench: a benchmark of situational awareness for autonomous agents under uncertainty.

Importing the package registers the Gymnasium environment ``sabench/GridWorld-v0`` (by its entry
point string: the env's module is imported by ``gymnasium.make`` or on the first use of
``sabench.GridWorldEnv``, so the command-line checks start without numpy's heavy neighbours).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from sabench.envs import ENV_ID

if TYPE_CHECKING:
    from sabench.envs.grid import GridWorldEnv
    from sabench.envs.parallel import GridWorldParallelEnv

__version__ = "0.1.0"

__all__ = ["ENV_ID", "GridWorldEnv", "__version__", "parallel_env"]


def __getattr__(name: str) -> Any:
    """``sabench.GridWorldEnv``, imported on first use (:mod:`sabench.envs.grid`)."""
    if name == "GridWorldEnv":
        from sabench.envs.grid import GridWorldEnv

        return GridWorldEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


def parallel_env(**kwargs: Any) -> GridWorldParallelEnv:
    """m o-agents among n x-agents as a PettingZoo ``ParallelEnv``.

    Takes the Gymnasium env's keyword arguments (``size``, ``radius``, ``obstacle_density``,
    ``n_xagents``, ``max_steps``, ...) plus ``n_oagents`` (default 2), ``max_cycles`` (PettingZoo's
    name of ``max_steps``), ``info_truth`` (default False: no info holds the x-agents' true cells)
    and ``render_mode`` (``human``, ``ansi``, ``rgb_array``); see
    :class:`sabench.envs.parallel.GridWorldParallelEnv`. PettingZoo's module layout (``env``,
    ``parallel_env``, ``raw_env``) is :mod:`sabench.envs.team`'s. PettingZoo is imported on the
    first call.
    """
    from sabench.envs.parallel import GridWorldParallelEnv

    return GridWorldParallelEnv(**kwargs)
