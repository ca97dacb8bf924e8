"""The package's floors: what a plugin imports sits low, and no arrow runs back up."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "sabench"


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
        elif isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
    return {m for m in out if m == "sabench" or m.startswith("sabench.")}


def _files(*parts: str) -> list[Path]:
    base = PKG.joinpath(*parts)
    return sorted(base.rglob("*.py")) if base.is_dir() else [base.with_suffix(".py")]


def test_the_ground_floor_imports_nothing_above_it() -> None:
    assert _imports(PKG / "io.py") == set()
    assert _imports(PKG / "types.py") <= {"sabench.errors"}
    assert _imports(PKG / "percept.py") <= {"sabench.envs.maps", "sabench.types"}
    # The trainers of three rooms write their progress through it: the standard library only.
    assert _imports(PKG / "progress.py") == set()


@pytest.mark.parametrize(
    ("floor", "above"),
    [
        ("estimators", ("sabench.controllers", "sabench.runner", "sabench.report")),
        ("sensing", ("sabench.controllers", "sabench.runner", "sabench.report")),
        ("conformal", ("sabench.controllers", "sabench.runner", "sabench.report")),
        ("envs", ("sabench.controllers", "sabench.estimators", "sabench.runner")),
        # The report reads job folders' status (runner.status) but runs nothing.
        ("report", ("sabench.runner.job", "sabench.runner.episode", "sabench.controllers")),
        ("models", ("sabench.runner", "sabench.report", "sabench.controllers")),
    ],
)
def test_no_import_runs_up_a_floor(floor: str, above: tuple[str, ...]) -> None:
    bad = {
        f"{path.relative_to(PKG)}: {module}"
        for path in _files(floor)
        for module in _imports(path)
        if module.startswith(above)
    }
    assert not bad, sorted(bad)
