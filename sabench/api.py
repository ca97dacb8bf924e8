"""``sabench.api.run_agent``: run episodes of any controller or estimator object, from Python.

The object needs no YAML and no package of its own: ``run_agent(MyController(), out_dir,
["size=20", "radius=3", "episodes=100"])`` runs the episodes of that config (the same worlds as
``python -m sabench.run`` with the same keys) with the object deciding, and writes the same job
folder (``episodes.csv``, ``metadata.json`` recording the object's class), so that the report
and ``sabench.compare`` read it like any other job.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from sabench.config import register_configs, to_run_config, validate
from sabench.paths import CONF_DIR
from sabench.plugins import ObjectConfig
from sabench.runner.job import run_job


def run_agent(
    controller: Any = None,
    out_dir: Path | str = "outputs/agent",
    overrides: Sequence[str] = (),
    *,
    estimator: Any = None,
    name: str | None = None,
) -> pd.DataFrame:
    """Run the episodes of the config ``overrides`` with ``controller`` (and/or ``estimator``).

    Args:
        controller: A :class:`sabench.controllers.Controller` object, or None for the config's.
        out_dir: The job folder (as ``hydra.run.dir`` of a run).
        overrides: Run keys, as on the command line (``["size=20", "episodes=50"]``).
        estimator: A :class:`sabench.estimators.Estimator` object, or None for the config's.
        name: The controller's option name in ``episodes.csv`` (default: its ``name`` attribute
            or its class's name).

    Returns:
        The episodes table written.

    Raises:
        ConfigError: a bad key or value, or an object of the wrong kind.
    """
    register_configs()
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        composed = compose("config", overrides=list(overrides))
    cfg = to_run_config(composed)
    resolved: dict[str, Any] = OmegaConf.to_container(composed, resolve=True)  # type: ignore[assignment]
    changes: dict[str, Any] = {}
    for group, obj, label in (("controller", controller, name), ("estimator", estimator, None)):
        if obj is None:
            continue
        plugin = ObjectConfig.of(group, obj, label)
        changes[group] = plugin
        resolved[group] = {"name": plugin.name, "_target_": plugin.target, "object": True}
    cfg = dataclasses.replace(cfg, **changes)
    validate(cfg)
    return run_job(cfg, Path(out_dir), resolved=resolved, overrides=list(overrides))
