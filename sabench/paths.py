"""Where the package finds its configs and its pretrained models.

In a checkout they are the top-level ``conf/`` and ``baselines/models/``; an installed wheel
carries copies of both inside the package (``sabench/conf/``, ``sabench/models/``, mapped in at
build time by ``setup.py``), so that ``python -m sabench.run`` works from any folder.
"""

from __future__ import annotations

from pathlib import Path

_HERE = Path(__file__).resolve().parent


def _first(*candidates: Path) -> Path:
    return next((c for c in candidates if c.is_dir()), candidates[0])


#: Hydra's config folder (``config.yaml`` and the groups).
CONF_DIR: Path = _first(_HERE.parent / "conf", _HERE / "conf")
#: The pretrained models and calibrations.
BASELINE_MODELS: Path = _first(_HERE.parent / "baselines" / "models", _HERE / "models")
