"""Build hook (pyproject.toml ``[tool.setuptools] cmdclass``): the wheel carries the configs and
the pretrained models inside the package.

A checkout keeps them at the top level (``conf/``, ``baselines/models/``); :mod:`sabench.paths`
finds them there, and in an installed wheel at ``sabench/conf/`` and ``sabench/models/``, which
this hook copies in when the wheel is built (an editable install reads the checkout's own).
setuptools loads this file by its path, without importing the package (which needs its
dependencies), so it imports nothing but setuptools and the standard library.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parents[1]
#: The model files a run may load (weights, sidecars, calibrations).
MODEL_SUFFIXES = {".pt", ".json", ".npz"}


class BuildWithData(build_py):
    """``build_py`` that also copies ``conf/`` and ``baselines/models/`` into the package."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return
        package = Path(self.build_lib) / "sabench"
        shutil.copytree(ROOT / "conf", package / "conf", dirs_exist_ok=True)
        models = package / "models"
        models.mkdir(parents=True, exist_ok=True)
        for path in sorted((ROOT / "baselines" / "models").iterdir()):
            if path.suffix in MODEL_SUFFIXES:
                shutil.copy2(path, models / path.name)
