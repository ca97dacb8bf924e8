"""sabench: a benchmark of situational awareness for autonomous agents under uncertainty.

Importing the package registers the Gymnasium environment ``sabench/GridWorld-v0``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from sabench.envs import ENV_ID, GridWorldEnv

if TYPE_CHECKING:
    from sabench.envs.parallel import GridWorldParallelEnv

__version__ = "0.1.0"

__all__ = ["ENV_ID", "GridWorldEnv", "__version__", "parallel_env"]


def parallel_env(**kwargs: Any) -> GridWorldParallelEnv:
    """m o-agents among n x-agents as a PettingZoo ``ParallelEnv``.

    Takes the Gymnasium env's keyword arguments (``size``, ``radius``, ``obstacle_density``,
    ``n_xagents``, ``max_steps``, ...) plus ``n_oagents`` (default 2); see
    :class:`sabench.envs.parallel.GridWorldParallelEnv`. PettingZoo is imported on the first call.
    """
    from sabench.envs.parallel import GridWorldParallelEnv

    return GridWorldParallelEnv(**kwargs)
