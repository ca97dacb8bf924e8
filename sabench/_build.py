"""Build hook (pyproject.toml ``[tool.setuptools] cmdclass``): the wheel carries the configs and
the pretrained models inside the package.

A checkout keeps them at the top level (``conf/``, ``baselines/models/``); :mod:`sabench.paths`
finds them there, and in an installed wheel at ``sabench/conf/`` and ``sabench/models/``, which
this hook copies in when the wheel is built (an editable install reads the checkout's own).
setuptools loads this file by its path, without importing the package (which needs its
dependencies), so it imports nothing but setuptools and the standard library.

It also writes ``sabench/_build_info.json``: the version and the git commit (with its dirty
flag) of the checkout the wheel is built from, which an installed sabench records as its
provenance (:func:`sabench.provenance.git_info`), since no checkout is there to ask.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path
from typing import Any

from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parents[1]
#: The model files a run may load (weights, sidecars, calibrations).
MODEL_SUFFIXES = {".pt", ".json", ".npz"}
#: The provenance file of a built wheel (:data:`sabench.provenance.BUILD_INFO`).
BUILD_INFO = "_build_info.json"


def build_info(version: str) -> dict[str, Any]:
    """The version, and the commit and dirty flag of the checkout at ``ROOT`` (None for both
    when it is not a git checkout: an sdist, a copy)."""
    spec = importlib.util.spec_from_file_location("_sabench_git", ROOT / "sabench" / "_git.py")
    if spec is None or spec.loader is None:
        raise RuntimeError(f"cannot load {ROOT / 'sabench' / '_git.py'}")
    git = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(git)
    found = git.checkout_commit(ROOT) or {"commit": None, "dirty": None}
    return {"version": version, **found}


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
        info = build_info(self.distribution.get_version())
        (package / BUILD_INFO).write_text(json.dumps(info, indent=2, sort_keys=True) + "\n")
