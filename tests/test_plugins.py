"""Your own controller or estimator: a class and a YAML outside the package, run like a built-in."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pandas as pd
import pytest

from sabench.errors import ConfigError
from sabench.preflight import preflight

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "my_controller"


def _plugin(tmp_path: Path, group: str, yaml: str, module: str = "") -> list[str]:
    (tmp_path / "myconf" / group).mkdir(parents=True, exist_ok=True)
    (tmp_path / "myconf" / group / "mine.yaml").write_text(textwrap.dedent(yaml))
    if module:
        (tmp_path / "myplugin.py").write_text(textwrap.dedent(module))
    return [f"hydra.searchpath=[file://{tmp_path / 'myconf'}]", f"{group}=mine"]


def test_the_example_runs_end_to_end_through_the_report(tmp_path: Path) -> None:
    """``sh examples/my_controller/run.sh`` as the README gives it: from the top of the
    checkout, no virtualenv active (no sabench on the PATH), so the script finds the project's
    .venv itself (when the tests run from another interpreter, PYTHON names it, as a user
    would)."""
    bins = {str(Path(sys.executable).parent), str(ROOT / ".venv" / "bin")}
    path = ":".join(p for p in os.environ["PATH"].split(":") if p not in bins)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHON", "VIRTUAL_ENV")}
    env.update(PATH=path, OUT=str(tmp_path / "out"))
    if Path(sys.executable).parent != ROOT / ".venv" / "bin":
        env["PYTHON"] = sys.executable
    script = EXAMPLE.relative_to(ROOT) / "run.sh"
    done = subprocess.run(["sh", str(script)], cwd=ROOT, capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    out = tmp_path / "out"
    episodes = pd.concat(pd.read_csv(p) for p in (out / "keepaway").glob("*/episodes.csv"))
    assert set(episodes["controller"]) == {"keepaway"} and len(episodes) == 100
    assert (out / "keepaway-report" / "README.md").exists()
    paired = pd.read_csv(out / "compare" / "paired.csv")
    assert sorted(paired["radius"]) == [0, 3] and (paired["pairs"] == 50).all()
    # Blind, the plugin and the game controller walk the same shortest path.
    assert paired.loc[paired["radius"] == 0, "steps_diff"].iloc[0] == 0
    assert not (EXAMPLE / "outputs").exists()


def test_the_example_says_how_to_get_a_python_with_sabench(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHON": str(tmp_path / "no-python"), "OUT": str(tmp_path / "out")}
    done = subprocess.run(
        ["sh", str(EXAMPLE / "run.sh")], capture_output=True, text=True, env=env, check=False
    )
    assert done.returncode == 2 and "make install" in done.stderr, done.stderr
    assert not (tmp_path / "out").exists()


@pytest.fixture
def in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


MODULE = """
    from sabench.controllers import Controller
    from sabench.estimators.reference import StationaryEstimator

    class Mine(Controller):
        def __init__(self, radius, caution=1.0):
            self.radius, self.caution = radius, caution
        def reset(self, briefing, path):
            self.path, self.size = path, briefing.size
        def act(self, percept, beliefs):
            r, c = percept.pos
            return self.path.next_action(r * self.size + c)

    class Still(StationaryEstimator):
        def __init__(self, horizon=10, update_every=1, patience=3):
            super().__init__(horizon, update_every)
            self.patience = patience

    class NotAController:
        pass
"""


def test_a_plugin_controller_and_estimator_build(in_tmp: Path) -> None:
    from sabench.plugins import PluginConfig

    argv = _plugin(
        in_tmp, "controller", "_target_: myplugin.Mine\nname: mine\ncaution: 2\n", MODULE
    )
    assert preflight([*argv, "-m", "radius=0,3"]) == 2
    cfg = PluginConfig("controller", "mine", "myplugin.Mine", {"caution": 2})
    built = cfg.build(radius=3)
    assert built.radius == 3 and built.caution == 2 and built.name == "mine"
    argv = _plugin(in_tmp, "estimator", "_target_: myplugin.Still\nname: mine\npatience: 5\n")
    assert preflight(argv) == 1


@pytest.mark.parametrize(
    ("group", "yaml", "needle"),
    [
        ("controller", "_target_: myplugin.Nope\nname: mine\n", "myplugin has no class Nope"),
        ("controller", "_target_: nomodule.Mine\nname: mine\n", "cannot import nomodule"),
        (
            "controller",
            "_target_: myplugin.NotAController\nname: mine\n",
            "is not a sabench.controllers.Controller",
        ),
        (
            "controller",
            "_target_: myplugin.Mine\nname: mine\ncare: 2\n",
            "unknown key 'controller.care' for myplugin.Mine (its constructor takes caution)",
        ),
        ("controller", "_target_: myplugin.Mine\nname: game\n", "is a built-in option's name"),
        (
            "estimator",
            "_target_: myplugin.Mine\nname: mine\n",
            "is not a sabench.estimators.Estimator",
        ),
    ],
)
def test_bad_plugins_are_one_line_errors(in_tmp: Path, group, yaml, needle) -> None:
    argv = _plugin(in_tmp, group, yaml, MODULE)
    with pytest.raises(ConfigError) as err:
        preflight(argv)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_run_agent_runs_an_object_into_a_job_folder(tmp_path: Path) -> None:
    from sabench.api import run_agent
    from sabench.controllers import Controller

    class Shortest(Controller):
        def reset(self, briefing, path):
            self.path, self.size = path, briefing.size

        def act(self, percept, beliefs):
            r, c = percept.pos
            return self.path.next_action(r * self.size + c)

    keys = ["size=8", "radius=2", "episodes=6", "progress=false"]
    mine = run_agent(Shortest(), tmp_path / "mine", keys, name="shortest")
    theirs = run_agent(None, tmp_path / "dijkstra", [*keys, "controller=dijkstra"])
    assert set(mine["controller"]) == {"shortest"}
    outcome = ["map_id", "steps", "collisions", "success"]
    assert mine[outcome].equals(theirs[outcome])  # the same worlds, the same moves
    assert (tmp_path / "mine" / "metadata.json").exists()
    with pytest.raises(ConfigError, match=r"is not a sabench\.controllers\.Controller"):
        run_agent(object(), tmp_path / "bad", keys)
    assert not (tmp_path / "bad").exists()
