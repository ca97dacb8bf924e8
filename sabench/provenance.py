"""What a result needs to be traced back: code version, package versions, machine."""

from __future__ import annotations

import os
import platform
import subprocess
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

import psutil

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


def git_info(repo: Path | None = None) -> dict[str, Any]:
    """``{"commit": sha or None, "dirty": bool or None}`` of the checkout holding sabench.

    ``dirty`` means a tracked file of the code, the configs or the models differs from the
    commit; changed result files under ``reports/`` and ``baselines/`` do not count.
    """
    where = repo or Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=where, capture_output=True, text=True, check=True
        ).stdout.strip()
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=where,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return {"commit": None, "dirty": None}
    changed = [line[3:] for line in status.splitlines() if line.strip()]
    return {"commit": commit, "dirty": any(not _is_output(path) for path in changed)}


def _is_output(path: str) -> bool:
    """A tracked path that results are written to (``make baseline`` rewrites them), so a change
    there is no change of the code: the reports and the result folders of ``baselines/``, but
    not ``baselines/models/``, whose weights change results."""
    path = path.strip('"').split(" -> ")[-1]
    if path.startswith("reports/"):
        return True
    return path.startswith("baselines/") and not path.startswith("baselines/models/")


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
