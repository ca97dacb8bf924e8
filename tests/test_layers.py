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
    # What a job folder's state is, read by the runner, the preflight and the report alike.
    assert _imports(PKG / "jobfolder.py") <= {"sabench.errors", "sabench.io"}


@pytest.mark.parametrize(
    ("floor", "above"),
    [
        ("estimators", ("sabench.controllers", "sabench.runner", "sabench.report")),
        ("sensing", ("sabench.controllers", "sabench.runner", "sabench.report")),
        ("conformal", ("sabench.controllers", "sabench.runner", "sabench.report")),
        ("envs", ("sabench.controllers", "sabench.estimators", "sabench.runner")),
        # The report reads job folders' state (sabench.jobfolder) but runs nothing.
        ("report", ("sabench.runner", "sabench.controllers")),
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


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


#: Every module of the package by its dotted name (a package by its ``__init__``).
MODULES: dict[str, Path] = {_module_name(p): p for p in sorted(PKG.rglob("*.py"))}


def _longest_module(name: str) -> str | None:
    """The module ``name`` names, or the nearest package above it that exists."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _module_imports(path: Path) -> set[str]:
    """The sabench modules ``path`` imports anywhere (in functions, under TYPE_CHECKING too):
    ``from sabench.x import y`` is ``sabench.x.y`` when that is a module, else ``sabench.x``."""
    this = _module_name(path)
    out: set[str | None] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(_longest_module(a.name) for a in node.names if a.name.startswith("sabench"))
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ""
            if node.level:
                package = this.split(".")
                if path.name != "__init__.py":
                    package.pop()
                base = package[: len(package) - node.level + 1]
                module = ".".join([*base, module] if module else base)
            if module != "sabench" and not module.startswith("sabench."):
                continue
            for alias in node.names:
                sub = f"{module}.{alias.name}"
                out.add(sub if sub in MODULES else _longest_module(module))
    out.discard(this)
    return {m for m in out if m is not None}


def _own_package(a: str, b: str) -> bool:
    """Whether one of the two is a package's ``__init__`` and the other inside that package (its
    re-exports: not a circle of two files)."""
    return (MODULES[a].name == "__init__.py" and b.startswith(f"{a}.")) or (
        MODULES[b].name == "__init__.py" and a.startswith(f"{b}.")
    )


def _import_graph() -> dict[str, set[str]]:
    return {
        module: {other for other in _module_imports(path) if not _own_package(module, other)}
        for module, path in MODULES.items()
    }


def _two_file_circles(graph: dict[str, set[str]]) -> set[tuple[str, str]]:
    return {
        (a, b) for a, targets in graph.items() for b in targets if a < b and a in graph.get(b, ())
    }


#: Circles of two modules still allowed, each with why.
ALLOWED_CIRCLES: dict[tuple[str, str], str] = {
    # Found when this test was written, in files outside that change: each
    # is a TYPE_CHECKING import of the module that imports it at run time. Break one, then
    # remove its entry (the test says when an entry is no longer a circle).
    ("sabench.envs.grid", "sabench.envs.render"): "render's type hint of GridWorldEnv",
    ("sabench.estimators.goal.estimator", "sabench.estimators.goal.relaxed"): (
        "relaxed's type hint of GoalEstimator"
    ),
    ("sabench.estimators.goal.estimator", "sabench.estimators.goal.rollout"): (
        "rollout's type hint of GoalEstimator"
    ),
    ("sabench.estimators.gru", "sabench.estimators.training"): (
        "training's type hint of GRUConfig (gru imports train_gru in functions)"
    ),
    ("sabench.controllers.dqn", "sabench.controllers.dqn_train"): (
        "the training env plays teammates with DQNController; dqn imports train_dqn only in "
        "DQNConfig.train_model and its module __getattr__ (the names that moved)"
    ),
}


def test_the_preflight_and_the_report_import_nothing_of_the_runner() -> None:
    """They read job folders through :mod:`sabench.jobfolder`, never the runner package."""
    files = [*_files("report"), PKG / "preflight.py", PKG / "sweeps.py"]
    bad = {
        f"{path.relative_to(PKG)}: {module}"
        for path in files
        for module in _module_imports(path) | _imports(path)
        if module == "sabench.runner" or module.startswith("sabench.runner.")
    }
    assert not bad, sorted(bad)


def test_the_import_graph_sees_every_kind_of_import() -> None:
    graph = _import_graph()
    # `from sabench.x import module`, in a function: the submodule itself.
    assert "sabench.adopt" in graph["sabench.config"]
    # `from sabench.x import name` of a package: its __init__ only.
    assert "sabench.controllers" in graph["sabench.config"]
    # Under TYPE_CHECKING.
    assert "sabench.envs.grid" in graph["sabench.envs.render"]
    # A package's __init__ and its own submodules are not edges.
    assert "sabench.sensing.config" not in graph["sabench.sensing"]


def test_no_two_modules_import_each_other() -> None:
    """No circle of two files, counting imports in functions and under TYPE_CHECKING."""
    circles = _two_file_circles(_import_graph())
    assert circles <= set(ALLOWED_CIRCLES), sorted(circles - set(ALLOWED_CIRCLES))
    stale = set(ALLOWED_CIRCLES) - circles
    assert not stale, f"no longer circles, remove them from ALLOWED_CIRCLES: {sorted(stale)}"
