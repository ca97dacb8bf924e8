"""Jobs: reproducibility, pairing, provenance, atomic and refused writes."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pandas as pd
import pytest

from sabench.errors import ResultsError
from sabench.io import sha256
from sabench.runner import RESULT_FILES, episode_seed, run_job
from sabench.runner.status import job_state
from tests.helpers import run_tiny, tiny_config, without_timing

ROOT = Path(__file__).resolve().parents[1]

REQUIRED = [
    "episode",
    "seed",
    "map_id",
    "controller",
    "estimator",
    "size",
    "radius",
    "n_xagents",
    "success",
    "steps",
    "shortest_path",
    "detour",
    "collisions",
    "collisions_agent",
    "collisions_obstacle",
    "collisions_wall",
    "steps_observed",
    "steps_estimating",
    "steps_shortest",
    "decision_cpu_s",
    "episode_cpu_s",
    "rss_peak_mb",
    "cpu_percent",
    "wall_s",
]


def test_episodes_csv_has_every_required_column(tmp_path: Path) -> None:
    table = run_tiny(tmp_path / "job")
    assert set(REQUIRED) <= set(table.columns)
    assert len(table) == 6
    assert (table["decision_cpu_s"] > 0).all()
    assert (table["decision_cpu_s"] <= table["episode_cpu_s"] + 1e-3).all()


def test_same_seed_twice_gives_identical_results(tmp_path: Path) -> None:
    a = run_tiny(tmp_path / "a", seed=5, episodes=10)
    b = run_tiny(tmp_path / "b", seed=5, episodes=10)
    pd.testing.assert_frame_equal(without_timing(a), without_timing(b))
    c = run_tiny(tmp_path / "c", seed=6, episodes=10)
    assert not a["map_id"].equals(c["map_id"])


def test_episodes_are_paired_across_radius(tmp_path: Path) -> None:
    tables = [run_tiny(tmp_path / f"r{r}", radius=r, episodes=12) for r in (0, 3, 7)]
    for other in tables[1:]:
        assert tables[0]["map_id"].tolist() == other["map_id"].tolist()
        assert tables[0]["shortest_path"].tolist() == other["shortest_path"].tolist()
        # The shortest-path controller ignores x-agents, which never react to it: identical runs.
        assert tables[0]["steps"].tolist() == other["steps"].tolist()
        assert tables[0]["collisions_agent"].tolist() == other["collisions_agent"].tolist()


def test_episode_seeds_depend_only_on_seed_and_episode() -> None:
    seeds = {episode_seed(s, e) for s in range(20) for e in range(50)}
    assert len(seeds) == 1000
    assert episode_seed(3, 4) == episode_seed(3, 4)


def test_metadata_and_status(tmp_path: Path) -> None:
    run_tiny(tmp_path / "job", record_steps=True)
    meta = json.loads((tmp_path / "job" / "metadata.json").read_text())
    for key in ("config", "git", "packages", "torch_threads", "machine", "schema", "job"):
        assert key in meta, key
    assert meta["torch_threads"] == 1
    head = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.strip()
    assert meta["git"]["commit"] == head  # the checkout that ran it
    assert meta["git"]["source"] == "checkout" and isinstance(meta["git"]["dirty"], bool)
    assert meta["packages"]["gymnasium"]
    status = json.loads((tmp_path / "job" / "status.json").read_text())
    assert status["status"] == "complete"
    for name in RESULT_FILES:
        assert status["files"][name] == sha256(tmp_path / "job" / name)
    steps = pd.read_csv(tmp_path / "job" / "steps.csv")
    episodes = pd.read_csv(tmp_path / "job" / "episodes.csv")
    assert len(steps) == episodes["steps"].sum()
    assert not list((tmp_path / "job").glob("*.tmp"))


def test_existing_results_are_never_overwritten(tmp_path: Path) -> None:
    run_tiny(tmp_path / "job")
    before = (tmp_path / "job" / "episodes.csv").read_bytes()
    with pytest.raises(ResultsError, match=r"another config \(seed: 0 -> 9\)"):
        run_tiny(tmp_path / "job", seed=9)
    assert (tmp_path / "job" / "episodes.csv").read_bytes() == before


def test_a_complete_job_of_the_same_config_is_kept(tmp_path: Path) -> None:
    first = run_tiny(tmp_path / "job")
    status = (tmp_path / "job" / "status.json").read_bytes()
    again = run_tiny(tmp_path / "job")
    assert (tmp_path / "job" / "status.json").read_bytes() == status  # nothing ran
    pd.testing.assert_frame_equal(first, again)


@pytest.mark.parametrize("damage", ["running", "failed", "corrupt", "half-written"])
def test_an_unfinished_job_is_cleared_and_run_again(tmp_path: Path, damage: str) -> None:
    job_dir = tmp_path / "job"
    clean = run_tiny(job_dir)
    if damage == "corrupt":
        (job_dir / "episodes.csv").write_text("episode\n0\n")
    else:
        (job_dir / "metadata.json").unlink()
        state = "running" if damage == "half-written" else damage
        (job_dir / "status.json").write_text(json.dumps({"status": state}))
        (job_dir / ".episodes.csv.abc.tmp").write_text("partial")
    assert job_state(job_dir).state == ("running" if damage == "half-written" else damage)
    again = run_tiny(job_dir)
    assert job_state(job_dir).state == "complete"
    assert not list(job_dir.glob("*.tmp"))
    pd.testing.assert_frame_equal(without_timing(clean), without_timing(again))


def test_compressed_episodes_are_deterministic_and_exact_but_for_timings(tmp_path: Path) -> None:
    from sabench.runner.job import write_episodes

    run_job(tiny_config(compress=True), tmp_path / "a")
    status = json.loads((tmp_path / "a" / "status.json").read_text())
    assert set(status["files"]) == {"episodes.csv.xz", "metadata.json", "danger.csv.xz"}
    assert not (tmp_path / "a" / "episodes.csv").exists()
    a = pd.read_csv(tmp_path / "a" / "episodes.csv.xz")
    plain = run_tiny(tmp_path / "plain")
    pd.testing.assert_frame_equal(without_timing(a), without_timing(plain))
    # The same table gives the same bytes (no timestamp in the file).
    for out in ("x", "y"):
        (tmp_path / out).mkdir()
        write_episodes(tmp_path / out, plain, compress=True)
    x, y = ((tmp_path / o / "episodes.csv.xz").read_bytes() for o in ("x", "y"))
    assert x == y


def test_a_failing_job_is_marked_failed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sabench.runner.job as job

    def boom(*args: object, **kwargs: object) -> None:
        raise RuntimeError("simulated crash")

    monkeypatch.setattr(job, "run_episode", boom)
    with pytest.raises(RuntimeError, match="simulated crash"):
        run_job(tiny_config(), tmp_path / "job")
    status = json.loads((tmp_path / "job" / "status.json").read_text())
    assert status["status"] == "failed"
    assert "simulated crash" in status["traceback"]
    assert not (tmp_path / "job" / "episodes.csv").exists()


def test_result_folders_do_not_make_the_checkout_dirty() -> None:
    from sabench._git import is_output as _is_output

    assert _is_output("reports/README.md")
    assert _is_output("baselines/paper_fig4/controller=dqn,radius=0/metadata.json")
    assert not _is_output("baselines/models/dqn-177c59594135.pt")  # weights change results
    assert not _is_output("sabench/runner/job.py")
    assert not _is_output("conf/experiment/paper_fig4.yaml")


def test_x_agents_are_paired_across_controllers(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Episode i of seed s: the same map and the same x-agent paths whoever drives the o-agent."""
    import sabench.envs.grid
    from sabench.controllers import DijkstraConfig, DQNConfig, GameConfig
    from sabench.envs import GridWorldEnv
    from sabench.estimators import GRUConfig

    Cells = list[tuple[int, int]]
    logs: dict[int, tuple[str, list[Cells], Cells]] = {}  # env seed -> map_id, x cells, o cells

    class Logged(GridWorldEnv):
        """The job's env, writing down every agent's cell at every step of every episode."""

        def reset(self, *, seed=None, options=None):  # type: ignore[no-untyped-def]
            obs, info = super().reset(seed=seed, options=options)
            assert seed is not None  # the runner always seeds the episode
            logs[seed] = (str(info["map_id"]), [self.xagent_pos], [self.agent_pos])
            self._log = logs[seed]
            return obs, info

        def step(self, action):  # type: ignore[no-untyped-def]
            out = super().step(action)
            self._log[1].append(self.xagent_pos)
            self._log[2].append(self.agent_pos)
            return out

    # The env the job builds from its config (EnvConfig.build), as the runner plays it.
    monkeypatch.setattr(sabench.envs.grid, "GridWorldEnv", Logged)
    controllers: dict[str, object] = {"dijkstra": DijkstraConfig(), "game": GameConfig()}
    # The committed DQN of radius 2, of the default flow (the GRU live, trust_horizon 7).
    controllers["dqn"] = DQNConfig(train_if_missing=False)
    runs = {}
    for name, controller in controllers.items():
        logs = {}
        table = run_tiny(
            tmp_path / name,
            controller=controller,
            estimator=GRUConfig(),
            trust_horizon=7,
            episodes=8,
            env={"n_xagents": 2},
        )
        assert (table["controller"] == name).all()
        runs[name] = (table, logs)
    assert len(runs) >= 2
    ref_table, ref_logs = runs["dijkstra"]
    for name, (table, logs) in runs.items():
        assert table["map_id"].tolist() == ref_table["map_id"].tolist(), name
        assert sorted(logs) == sorted(ref_logs), name  # the same episode seeds (and warm-up)
        for seed, (map_id, xpaths, _) in logs.items():
            ref_map, ref_x, _ = ref_logs[seed]
            assert map_id == ref_map, (name, seed)
            common = min(len(xpaths), len(ref_x))  # episodes end when the o-agent arrives
            assert common > 1
            assert xpaths[:common] == ref_x[:common], (name, seed)
    # The o-agents did go their own ways, so x-agents that drew from a stream the o-agent's
    # moves touch would have shown it.
    game_logs = runs["game"][1]
    assert any(game_logs[s][2] != ref_logs[s][2] for s in ref_logs)


def test_a_ctrl_c_that_was_swallowed_still_stops_the_job(tmp_path: Path) -> None:
    """The Ctrl-C flag is checked between episodes: the job ends interrupted, not complete."""
    from sabench.runner.job import INTERRUPT

    INTERRUPT.set()
    try:
        with pytest.raises(KeyboardInterrupt):
            run_job(tiny_config(episodes=3), tmp_path / "job")
    finally:
        INTERRUPT.clear()
    assert job_state(tmp_path / "job").state == "interrupted"
