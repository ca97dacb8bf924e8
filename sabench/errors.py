"""The exceptions sabench raises on purpose.

``ConfigError`` is what the command line prints as one line, without a traceback. It subclasses
``ValueError`` so that library users who catch the built-in keep working.
"""

from __future__ import annotations


class SabenchError(Exception):
    """Base class of every error raised on purpose by sabench."""


class ConfigError(SabenchError, ValueError):
    """A configuration value is out of range, of the wrong type or unknown."""


class ResultsError(SabenchError):
    """Result files are missing, inconsistent or would be overwritten."""


class MapGenerationError(SabenchError, RuntimeError):
    """No valid map (reachable start/goal pairs) could be drawn for the requested settings."""


class ModelError(SabenchError):
    """A saved model is missing, corrupted or does not match the config that asks for it."""
