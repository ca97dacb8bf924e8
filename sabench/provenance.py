"""What a result needs to be traced back: code version, package versions, machine."""

from __future__ import annotations

import json
import os
import platform
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

import psutil

from sabench._git import checkout_commit

#: Packages whose versions every result records.
PACKAGES: tuple[str, ...] = (
    "sabench",
    "numpy",
    "scipy",
    "pandas",
    "gymnasium",
    "stable-baselines3",
    "torch",
    "hydra-core",
    "omegaconf",
    "psutil",
    "matplotlib",
    "tqdm",
)


#: The file the wheel's build hook (:mod:`sabench._build`) writes into the package: the version
#: and the commit the wheel was built from.
BUILD_INFO = "_build_info.json"
#: The package's folder; in a checkout, the folder above it is the top of the git work tree.
_PACKAGE = Path(__file__).resolve().parent


def git_info(repo: Path | None = None) -> dict[str, Any]:
    """Where the running code comes from: ``{"commit", "dirty", "version", "source"}``.

    - From a checkout (the folder above the package is the top of its git work tree), the
      checkout's ``HEAD`` and whether its code differs from it
      (:func:`sabench._git.checkout_commit`); ``source`` is ``"checkout"``.
    - From an installed wheel, the commit and dirty flag of the checkout it was built from, as
      the build recorded them (``sabench/_build_info.json``); ``source`` is ``"wheel"``. A
      repository that merely encloses the virtualenv is never asked.
    - Otherwise (a wheel built without git, say) ``commit`` and ``dirty`` are None and
      ``source`` is ``"unknown"``.

    Args:
        repo: Ask this checkout instead of the package's own (tests).
    """
    from sabench import __version__

    found = checkout_commit(repo or _PACKAGE.parent)
    if found is not None:
        return {**found, "version": __version__, "source": "checkout"}
    built = _build_info()
    if built is not None:
        return {
            "commit": built.get("commit"),
            "dirty": built.get("dirty"),
            "version": built.get("version", __version__),
            "source": "wheel",
        }
    return {"commit": None, "dirty": None, "version": __version__, "source": "unknown"}


def _build_info() -> dict[str, Any] | None:
    """What the wheel's build recorded (None: not an installed wheel, or a broken record)."""
    file = _PACKAGE / BUILD_INFO
    try:
        data = json.loads(file.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def package_versions() -> dict[str, str | None]:
    """Installed version of each of :data:`PACKAGES` (None when absent).

    Read once per process (the versions of what the process has imported cannot change under
    it; reading the installed metadata costs a few tens of ms, paid by every job otherwise).
    """
    return dict(_package_versions())


@lru_cache(maxsize=1)
def _package_versions() -> tuple[tuple[str, str | None], ...]:
    out: list[tuple[str, str | None]] = []
    for name in PACKAGES:
        try:
            out.append((name, metadata.version(name)))
        except metadata.PackageNotFoundError:
            out.append((name, None))
    return tuple(out)


def machine_info() -> dict[str, Any]:
    """Platform, Python, CPU count and total memory of this machine."""
    return {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count_logical": psutil.cpu_count(logical=True),
        "cpu_count_physical": psutil.cpu_count(logical=False),
        "affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "memory_total_gb": round(psutil.virtual_memory().total / 2**30, 2),
    }
