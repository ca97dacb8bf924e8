"""Moved to :mod:`sabench.io` (the ground floor); kept so that older imports still work."""

from sabench.io import *  # noqa: F403
from sabench.io import __all__  # noqa: F401
