"""The git commit of a sabench checkout, asked of git itself (standard library only).

Two places need it: :mod:`sabench.provenance`, for a run from a checkout, and the wheel's build
hook (:mod:`sabench._build`), which records the commit a wheel is built from. The build hook
runs before the package's dependencies exist, so this module imports nothing but the standard
library, and the hook loads it by its path.

A folder counts as the checkout only when it is the top of its git work tree: a wheel installed
into a virtualenv that happens to lie inside some other repository must never record that
repository's commit.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

#: Tracked paths whose changes are results, not code: ``make baseline`` and ``make report``
#: rewrite them, so a change there leaves the code clean. ``baselines/models/`` is code (its
#: weights change results).
OUTPUT_PREFIXES: tuple[str, ...] = ("reports/", "baselines/")
CODE_UNDER_OUTPUTS: tuple[str, ...] = ("baselines/models/",)


def _git(root: Path, *args: str) -> str:
    return subprocess.run(
        ["git", *args], cwd=root, capture_output=True, text=True, check=True, timeout=30
    ).stdout


def is_output(path: str) -> bool:
    """Whether a tracked path (as ``git status --porcelain`` names it) is a result file."""
    path = path.strip('"').split(" -> ")[-1]
    return path.startswith(OUTPUT_PREFIXES) and not path.startswith(CODE_UNDER_OUTPUTS)


def checkout_commit(root: Path) -> dict[str, object] | None:
    """``{"commit": sha, "dirty": bool}`` of the git checkout whose top is ``root``.

    ``dirty`` means a tracked file of the code, the configs or the models differs from the
    commit (untracked files and changed results under ``reports/`` and ``baselines/`` do not
    count).

    Returns:
        None when ``root`` is not the top of a git work tree (no git, no repository, or a
        repository that merely encloses ``root``).
    """
    try:
        top = _git(root, "rev-parse", "--show-toplevel").strip()
        if not top or Path(top).resolve() != root.resolve():
            return None
        commit = _git(root, "rev-parse", "HEAD").strip()
        status = _git(root, "status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return None
    changed = [line[3:] for line in status.splitlines() if line.strip()]
    return {"commit": commit, "dirty": any(not is_output(path) for path in changed)}
