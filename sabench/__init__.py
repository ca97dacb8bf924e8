"""sabench: a benchmark of situational awareness for autonomous agents under uncertainty.

Importing the package registers the Gymnasium environment ``sabench/GridWorld-v0``.
"""

from __future__ import annotations

from sabench.envs import ENV_ID, GridWorldEnv

__version__ = "0.1.0"

__all__ = ["ENV_ID", "GridWorldEnv", "__version__"]
