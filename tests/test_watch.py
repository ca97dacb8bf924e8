"""``python -m sabench.watch``: the replay is the job's episode, one frame per step, bad input is
one line; and the ``on_step`` hook and the ``record_steps`` columns it rests on."""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from PIL import Image

from sabench import watch
from sabench.monitor import EpisodeMonitor
from sabench.runner import run_job
from sabench.runner.episode import StepView, run_episode
from tests.helpers import without_timing

ROOT = Path(__file__).resolve().parents[1]
#: A tiny config as the command line gives it (game + Kalman: no model to load).
ADAPTIVE = ["conformal.method=adaptive", "conformal.gamma=0.5"]
KEYS = ["size=8", "radius=2", "episodes=4", "controller=game", "estimator=kalman", "seed=0"]


def _job(tmp_path: Path, keys: list[str]) -> pd.DataFrame:
    """The episodes of the job of ``keys``, run by the runner itself (the reference): the table
    it wrote as episodes.csv, with the exact values and types it had before the CSV."""
    table = run_job(watch.load_config(keys), tmp_path / "job", overrides=keys)
    written = pd.read_csv(tmp_path / "job" / "episodes.csv")
    assert written["steps"].tolist() == table["steps"].tolist()
    assert (table["steps"] > 1).all()  # every episode has frames to compare
    return table


def _refused(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    with pytest.raises(SystemExit) as exit_info:
        watch.main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("sabench: error: "), err
    return err


def test_the_gif_has_one_frame_per_step_of_the_jobs_episode(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    table = _job(tmp_path, KEYS)
    for episode in (1, 3):
        gif = tmp_path / f"ep{episode}.gif"
        watch.main([*KEYS, "--episode", str(episode), "--out", str(gif)])
        steps = int(table["steps"].iloc[episode])
        with Image.open(gif) as image:
            assert image.format == "GIF"
            assert image.n_frames == steps
            assert image.size == (600, 690)
        err = capsys.readouterr().err
        assert f"({steps} frames, " in err and f": {steps} steps" in err
        assert gif.stat().st_size < 400_000
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.parametrize(
    ("keys", "episode"),
    [
        ([*KEYS[:4], "estimator=kalman"], 2),
        ([*KEYS[:4], "estimator=gru"], 2),
        # adaptive regions learn from episode to episode (quickly at gamma 0.5): the earlier
        # episodes are replayed first (size 10: the Kalman filter's calibration is committed)
        (["size=10", "estimator=kalman", "controller.belief=region", *ADAPTIVE], 5),
    ],
)
def test_the_replay_is_the_jobs_episode(tmp_path: Path, keys: list[str], episode: int) -> None:
    keys = [*keys, "episodes=6"]
    table = _job(tmp_path, keys)
    done = watch.replay(watch.load_config(keys), episode)
    assert len(done.frames) == table["steps"].iloc[episode]
    got = without_timing(pd.DataFrame([done.row]))
    want = without_timing(table.iloc[[episode]].reset_index(drop=True))
    pd.testing.assert_frame_equal(got, want)


def test_frames_writes_one_png_per_step(tmp_path: Path) -> None:
    table = _job(tmp_path, KEYS)
    frames = tmp_path / "frames"
    frames.mkdir()
    (frames / "step-0999.png").write_bytes(b"stale")  # of a longer episode: removed
    (frames / "notes.txt").write_text("mine")  # anything else: kept
    watch.main([*KEYS, "--episode", "0", "--frames", str(frames), "--fps", "2"])
    pngs = sorted(frames.glob("step-*.png"))
    assert [p.name for p in pngs] == [f"step-{t:04d}.png" for t in range(table["steps"].iloc[0])]
    for png in pngs:
        with Image.open(png) as image:
            assert image.format == "PNG" and image.size == (600, 690)
    assert (frames / "notes.txt").read_text() == "mine"
    assert not (tmp_path / "ep.gif").exists()


@pytest.mark.parametrize(
    ("args", "said"),
    [
        (["nosuchkey=1"], "unknown key 'nosuchkey'"),
        (["obstacle_density=0.2"], "did you mean 'env.obstacle_density'"),
        (["radius=-1"], "'radius' must be >= 0"),
        (["radius=1,2"], "is a sweep"),
        (["task=horizon"], "task=horizon"),
        (["--episode", "-1"], "'--episode' must be >= 0 (got -1)"),
        (["--episode", "4"], "'--episode' 4 is not an episode of this config"),
        (["--episode", "x"], "invalid int value"),
        (["--fps", "0"], "'--fps' must be in (0, 50]"),
        (["--nosuchflag"], "unrecognized arguments: --nosuchflag"),
    ],
)
def test_bad_input_is_one_line_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], said: str
) -> None:
    gif = tmp_path / "ep.gif"
    assert said in _refused(capsys, [*KEYS, *args, "--out", str(gif)])
    assert not list(tmp_path.iterdir())


def test_bad_outputs_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    (tmp_path / "dir.gif").mkdir()
    assert "nothing to write" in _refused(capsys, KEYS)
    assert "must end in .gif or .mp4" in _refused(capsys, [*KEYS, "--out", str(tmp_path / "a.png")])
    assert "cannot be made" in _refused(capsys, [*KEYS, "--out", str(blocker / "a.gif")])
    assert "is a file" in _refused(capsys, [*KEYS, "--frames", str(blocker)])
    assert "is a folder" in _refused(capsys, [*KEYS, "--out", str(tmp_path / "dir.gif")])
    monkeypatch.setattr(watch.cli, "_ffmpeg_available", lambda: False)
    assert "needs ffmpeg" in _refused(capsys, [*KEYS, "--out", str(tmp_path / "a.mp4")])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir.gif", "file"]


def test_the_command_line_refuses_a_bad_key_in_one_line(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "sabench.watch", "nosuchkey=1", "--out", str(tmp_path / "a.gif")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    assert done.stderr.startswith("sabench: error: unknown key 'nosuchkey'")
    assert done.stderr.count("\n") == 1 and not done.stdout
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("sensing", ["fixed", "periodic"])
def test_on_step_changes_nothing_and_sees_every_step(sensing: str) -> None:
    # lines of sight long enough to be cut by an obstacle
    wide = ["size=10", "radius=4", "episodes=6", "env.obstacle_density=0.25"]
    cfg = watch.load_config([*KEYS, *wide, f"sensing={sensing}"])
    env, agent, labels, policy = watch.build_agent(cfg)
    plain_log: list[dict[str, object]] = []
    hooked_log: list[dict[str, object]] = []
    views: list[StepView] = []
    for episode in range(cfg.episodes):
        views.clear()
        monitor = EpisodeMonitor()
        plain = run_episode(env, agent, 0, episode, labels, monitor, plain_log, sensing=policy)
        hooked = run_episode(
            env,
            agent,
            0,
            episode,
            labels,
            monitor,
            hooked_log,
            sensing=policy,
            on_step=views.append,
        )
        pd.testing.assert_frame_equal(
            without_timing(pd.DataFrame([plain])), without_timing(pd.DataFrame([hooked]))
        )
        assert [v.t for v in views] == list(range(plain["steps"]))
        for before, after in itertools.pairwise(views):
            assert before.pos_after == after.pos and before.x_after == after.x_before
        assert views[-1].collisions_total == plain["collisions"]
        assert views[-1].terminated == plain["success"]
        for name in ("observed", "estimating", "shortest"):
            assert sum(v.branch == name for v in views) == plain[f"steps_{name}"]
        # one x-agent: the line-of-sight cells are what the sensing cost counts, step by step
        assert sum(len(v.sight) for v in views) == plain["sensing_los_cells"]
        assert sum(v.window.cells for v in views) == plain["sensing_window_cells"]
        for view in views:
            assert set(view.seen) <= view.in_window  # perfect sensors: seen means in the window
            assert all(
                view.window.contains(r - view.pos[0], c - view.pos[1]) for r, c in view.sight
            )
        steps = [s for s in hooked_log if s["episode"] == episode]
        assert [s["x_cells"] for s in steps] == [
            ";".join(f"{r},{c}" for r, c in v.x_after) for v in views
        ]
        assert [s["radius_used"] for s in steps] == [v.window.reach for v in views]
        blind = [v.window.blind for v in views]
        assert any(blind) == (sensing == "periodic" and len(views) > 1)
    assert plain_log == hooked_log


def test_record_steps_has_the_cells_the_beliefs_and_the_reach(tmp_path: Path) -> None:
    run_job(watch.load_config([*KEYS, "record_steps=true"]), tmp_path / "job")
    steps = pd.read_csv(tmp_path / "job" / "steps.csv", keep_default_na=False)
    episodes = pd.read_csv(tmp_path / "job" / "episodes.csv")
    assert len(steps) == episodes["steps"].sum()
    assert {"x_cells", "radius_used", "beliefs"} <= set(steps.columns)
    assert (steps["radius_used"] == 2).all()
    for cells in steps["x_cells"]:
        (r, c) = (int(v) for v in cells.split(","))  # one x-agent
        assert 0 <= r < 8 and 0 <= c < 8
    tracked = steps[steps["branch"] != "shortest"]
    assert len(tracked) and (tracked["beliefs"] != "").all()
    for text, since in zip(tracked["beliefs"], tracked["since_seen"], strict=True):
        index, cell, p, age = text.split(";")[0].split(":")
        assert index == "0" and len(cell.split(",")) == 2 and 0 < float(p) <= 1
        assert int(age) >= 0 and (since == -1 or int(age) == since)
    assert (steps.loc[steps["branch"] == "shortest", "beliefs"] == "").all()


def test_the_gallery_s_rule_picks_by_the_episodes_tables() -> None:
    from sabench.watch.gallery import choose

    blind = pd.DataFrame(
        {"collisions_agent": [1, 0, 2, 1, 1], "steps": [9] * 5, "steps_estimating": [0] * 5}
    ).rename_axis("episode")
    seeing = pd.DataFrame(
        {
            "collisions_agent": [0, 0, 0, 1, 0],
            "steps": [12, 8, 10, 9, 14],
            "steps_estimating": [3, 7, 7, 1, 2],
        }
    ).rename_axis("episode")
    picked = choose(blind, seeing)
    # Avoided in episodes 0, 2, 4 (12, 10, 14 steps): the median by length is episode 0.
    assert picked["avoided"][0] == 0 and picked["blind"][0] == 0
    assert "of the 3 episodes" in picked["avoided"][1]
    assert picked["estimating"][0] == 1  # 7 estimating steps, the smaller of 1 and 2
