"""A bad key or value is reported before the heavy libraries are imported.

The time itself is measured by ``python -m sabench.bench`` (its command-line table), never
asserted here; what a test can hold is the cause of the speed: which modules were loaded when
the error line was written.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sabench.bench.cli import CLI_CASES, bench_cli

#: Modules a config check must not wait for (about 3 s together on a 2-core machine).
HEAVY = ("torch", "stable_baselines3", "filterpy", "scipy.stats", "pandas", "matplotlib")

#: Runs ``python -m <argv[2]>`` in this process; at the first write of "error:" to stderr it
#: notes which of the modules named in argv[1] are loaded, and prints that as JSON at the end.
PROBE = """
import json, runpy, sys
heavy = json.loads(sys.argv[1])
module, args = sys.argv[2], sys.argv[3:]
seen = {}

class Probe:
    def __init__(self, stream):
        self.stream = stream
    def write(self, text):
        if "error:" in text and "loaded" not in seen:
            seen["loaded"] = sorted(m for m in heavy if m in sys.modules)
        return self.stream.write(text)
    def __getattr__(self, name):
        return getattr(self.stream, name)

sys.stderr = Probe(sys.stderr)
sys.argv = [module, *args]
try:
    runpy.run_module(module, run_name="__main__", alter_sys=True)
except SystemExit as exc:
    seen["code"] = exc.code
finally:
    print(json.dumps(seen))
"""


def _probe(
    args: list[str], cwd: Path, module: str = "sabench.run"
) -> tuple[dict[str, object], str]:
    env = {**os.environ, "HYDRA_FULL_ERROR": "0"}
    done = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(HEAVY), module, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    return json.loads(done.stdout.strip().splitlines()[-1]), done.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["foo=1"], "sabench: error: unknown key 'foo' (in 'foo=1')"),
        (["radius=-1"], "sabench: error: 'radius' must be >= 0 (got -1)"),
        (["estimator=kalman", "episodes=0"], "sabench: error: 'episodes' must be >= 1 (got 0)"),
        (
            ["-m", "controller=dqn", "radius=0,-1"],
            "sabench: error: 'radius' must be >= 0 (got -1) (job controller=dqn,radius=-1)",
        ),
        (["objective=foo"], "sabench: error: 'objective' 'foo': unknown column 'foo'"),
    ],
)
def test_a_bad_key_or_value_is_reported_before_heavy_imports(
    tmp_path: Path, args: list[str], message: str
) -> None:
    seen, stderr = _probe(args, tmp_path)
    assert seen["code"] == 2
    (line,) = stderr.strip().splitlines()
    assert line.startswith(message)
    assert seen["loaded"] == [], f"imported before the error line: {seen['loaded']}"
    assert not (tmp_path / "outputs").exists()


def test_the_train_command_checks_before_heavy_imports_too(tmp_path: Path) -> None:
    seen, stderr = _probe(["estimator=kalman", "radius=-1"], tmp_path, "sabench.train")
    assert seen["code"] == 2
    assert stderr.strip() == "sabench.train: error: 'radius' must be >= 0 (got -1)"
    assert seen["loaded"] == [], f"imported before the error line: {seen['loaded']}"


def test_importing_sabench_registers_the_env_and_loads_no_world() -> None:
    code = (
        "import sys, sabench\n"
        "loaded = sorted(m for m in ('sabench.envs.grid', 'scipy.sparse') if m in sys.modules)\n"
        "import gymnasium as gym\n"
        "env = gym.make('sabench/GridWorld-v0', size=6)\n"
        "from sabench.envs.grid import GridWorldEnv\n"
        "assert isinstance(env.unwrapped, GridWorldEnv)\n"
        "assert sabench.GridWorldEnv is GridWorldEnv\n"
        "assert sabench.envs.GridWorldEnv is GridWorldEnv\n"
        "print(loaded)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_the_cli_table_has_a_row_per_case_and_the_floor() -> None:
    rows = bench_cli(runs=1)
    assert [r[0] for r in rows[:-1]] == [what for what, _, _ in CLI_CASES]
    assert [r[4] for r in rows[:-1]] == [code for _, _, code in CLI_CASES]
    assert rows[-1][-1] == "1.00"
    assert all(float(r[2]) > 0 for r in rows)  # type: ignore[arg-type]
