"""Sensing policies: each window on hand-made situations, its cost, pairing and refusals."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sabench.config import validate
from sabench.controllers import DQNConfig, GameConfig, XAgentBelief
from sabench.errors import ConfigError
from sabench.estimators import GRUConfig
from sabench.sensing import (
    DiamondSensingConfig,
    FixedSensingConfig,
    HeadingSensingConfig,
    PeriodicSensingConfig,
    RiskSensing,
    RiskSensingConfig,
    Window,
)
from sabench.types import MOVES
from tests.helpers import run_tiny, tiny_config, without_timing

UP, LEFT, DOWN, RIGHT = range(4)


def _belief(cell, nxt, age=0):
    return XAgentBelief(0, cell if age == 0 else None, age, {cell: 1.0}, nxt)


def test_windows_of_the_square_and_the_blind_step() -> None:
    w = Window.square(2)
    assert w.cells == 25 and w.reach == 2
    assert w.contains(-2, 2) and not w.contains(3, 0)
    blind = Window.square(0)
    assert blind.blind and blind.cells == 0 and not blind.contains(0, 0)


def _brute_cells(w: Window) -> int:
    span = range(-8, 9)
    return sum(w.contains(dr, dc) for dr in span for dc in span)


def test_the_diamond_and_cut_windows_count_what_they_contain() -> None:
    for r in range(6):
        d = Window.diamond(r)
        assert d.cells == _brute_cells(d) == (2 * r * (r + 1) + 1 if r else 0)
        assert d.reach == r
    assert Window.diamond(2).contains(0, -2) and not Window.diamond(2).contains(1, -2)
    for box in (Window(4, 1, 2, 2), Window(0, 3, 5, 1), Window(2, 2, 2, 2)):
        for m in range(6):
            cut = box.cut("diamond", m)
            assert cut.cells == _brute_cells(cut), (box, m)
        assert box.cut("square", 1) == box


def test_the_diamond_of_radius_two_is_the_next_step_s_danger_set() -> None:
    # Every relative cell from which an x-agent can meet the o-agent at the next step (same cell,
    # a swap, or walking into a blocked o-agent), whatever either does: exactly diamond(2).
    danger = set()
    for dr in range(-4, 5):
        for dc in range(-4, 5):
            for xr, xc in MOVES:
                for o in (*MOVES, (0, 0)):  # (0, 0): the o-agent blocked in place
                    meet = (dr + xr, dc + xc) == o
                    swap = (dr, dc) == o and (dr + xr, dc + xc) == (0, 0)
                    if meet or swap:
                        danger.add((dr, dc))
    window = Window.diamond(2)
    square = {(dr, dc) for dr in range(-4, 5) for dc in range(-4, 5) if window.contains(dr, dc)}
    assert danger == square
    assert not danger <= {c for c in square if Window.square(1).contains(*c)}


def test_fixed_and_periodic() -> None:
    fixed = FixedSensingConfig().build(3)
    assert all(fixed.window(t, (5, 5), UP, [], None) == Window.square(3) for t in range(5))
    periodic = PeriodicSensingConfig(k=3).build(3)
    seen = [periodic.window(t, (5, 5), UP, [], None).reach for t in range(7)]
    assert seen == [3, 0, 0, 3, 0, 0, 3]
    assert PeriodicSensingConfig(r_max=2).build(5).window(0, (0, 0), UP, [], None).reach == 2


def test_risk_widens_on_danger_and_narrows_when_nothing_is_tracked() -> None:
    risk = RiskSensing(
        r_max=4,
        r_min=1,
        r_track=2,
        reach=2,
        flag_prob=0.2,
        hold=3,
        grow_every=2,
        risk_by_age=np.array([0.1, 0.2, 0.5]),
        r_risk=0.3,
    )
    pos = (5, 5)
    # Nothing sensed yet: r_min, widened by one every 2 steps from the start, up to r_max.
    assert [risk.window(t, pos, UP, [], None).reach for t in (0, 1, 2, 5, 20)] == [1, 1, 2, 3, 4]
    # Something sensed 2 steps ago, nothing dangerous: r_track.
    far = _belief((0, 0), {(0, 1): 1.0})
    assert risk.window(9, pos, UP, [far], 2).reach == 2
    # A flagged predicted cell within reach: r_max.
    near = _belief((5, 8), {(5, 7): 0.6, (4, 8): 0.4})
    assert risk.window(9, pos, UP, [near], 0).reach == 4
    # Below flag_prob it does not count.
    faint = _belief((5, 8), {(5, 7): 0.1, (4, 9): 0.9})
    assert risk.window(9, pos, UP, [faint], 0).reach == 2
    # A hidden x-agent whose prediction risk at its age exceeds R_max: r_max.
    old = _belief((0, 0), {(0, 1): 1.0}, age=2)
    assert risk.window(9, pos, UP, [old], 2).reach == 4
    # Tracking lapsed 3 steps past hold: r_min + 1 (one unit of widening per 2 steps).
    assert risk.window(9, pos, UP, [], 3 + 1 + 2).reach == 2
    # Without a calibration every tracked x-agent is risky.
    blunt = RiskSensingConfig(r_min=1).build(4)
    assert blunt.window(0, pos, UP, [far], 0).reach == 4


def test_heading_looks_ahead_of_the_planned_move() -> None:
    heading = HeadingSensingConfig(back=1, side=2, shape="square").build(4)
    up = heading.window(0, (5, 5), UP, [], None)
    assert up == Window(4, 1, 2, 2) and up.cells == 6 * 5
    assert up.contains(-4, 2) and not up.contains(2, 0) and not up.contains(0, 3)
    assert heading.window(0, (5, 5), RIGHT, [], None) == Window(2, 2, 1, 4)
    assert heading.window(0, (5, 5), DOWN, [], None) == Window(1, 4, 2, 2)
    assert heading.window(0, (5, 5), LEFT, [], None) == Window(2, 2, 4, 1)
    assert up.cells < Window.square(4).cells
    # The default diamond shape cuts the rectangle to Manhattan distance r_max.
    cut = HeadingSensingConfig(back=1, side=2).build(4).window(0, (5, 5), UP, [], None)
    assert cut == Window(4, 1, 2, 2, manhattan=4)
    assert cut.contains(-2, 2) and not cut.contains(-4, 1) and cut.cells == 24


def test_no_window_charges_cells_the_env_cannot_sense() -> None:
    """The env senses the square of radius r_max: the square heading window at r = 1 (back 1,
    side 2) charged 15 cells where the env senses 9."""
    heading = HeadingSensingConfig(back=1, side=2, shape="square").build(1)
    for action in (UP, DOWN, LEFT, RIGHT):
        w = heading.window(0, (5, 5), action, [], None)
        assert w.cells <= Window.square(1).cells and w.reach <= 1
        assert not w.contains(0, 2) and not w.contains(2, 0)
    assert heading.window(0, (5, 5), UP, [], None) == Window(1, 1, 1, 1)
    # Any window is cut to the env's square before the runner counts it.
    assert Window(1, 4, 2, 0).within(2) == Window(1, 2, 2, 0)
    assert Window.diamond(3).within(3) == Window.diamond(3)
    assert Window(2, 2, 2, 2).within(0).blind


def test_diamond_policy_and_the_risk_policy_s_shape() -> None:
    diamond = DiamondSensingConfig().build(3)
    assert all(diamond.window(t, (5, 5), UP, [], None) == Window.diamond(3) for t in range(3))
    # Nothing tracked yet: the default r_min is 0 (blind), widened by one every 4 steps, in
    # the default diamond shape.
    risk = RiskSensingConfig().build(5)
    assert risk.window(0, (5, 5), UP, [], None).blind
    assert risk.window(8, (5, 5), UP, [], None) == Window.diamond(2)
    square = RiskSensingConfig(shape="square", grow_every=0, r_min=2).build(5)
    assert square.window(0, (5, 5), UP, [], None) == Window.square(2)
    # It adapts below r = 2 (an r_min of 2 made risk at r_max <= 2 the plain diamond): at
    # r_max = 1 and 2 it is blind with nothing tracked and full with an x-agent near.
    near = _belief((5, 6), {(5, 6): 1.0})
    for r_max in (1, 2):
        small = RiskSensingConfig().build(r_max)
        assert small.window(0, (5, 5), UP, [], None).blind
        assert small.window(0, (5, 5), UP, [near], 0) == Window.diamond(r_max)


def test_risk_radius_after_tracking_lapses() -> None:
    """hold = 3, grow_every = 2, r_min = 1: tracked up to 3 steps after a sighting, then r_min,
    widened by one every 2 steps (waited = since_seen - hold - 1)."""
    risk = RiskSensingConfig(r_min=1, r_track=3, hold=3, grow_every=2).build(5)
    radii = {s: risk.window(20, (5, 5), UP, [], s).reach for s in (3, 4, 5, 6, 7, 8)}
    assert radii == {3: 3, 4: 1, 5: 1, 6: 2, 7: 2, 8: 3}


def test_fixed_sensing_gives_today_s_episodes_and_costs_its_square(tmp_path: Path) -> None:
    base = run_tiny(tmp_path / "a", controller=GameConfig(), estimator=GRUConfig(), episodes=6)
    same = run_tiny(
        tmp_path / "b",
        controller=GameConfig(),
        estimator=GRUConfig(),
        episodes=6,
        sensing=PeriodicSensingConfig(k=1),  # every step: the fixed square through the filter
    )
    cols = [c for c in base.columns if not c.startswith("sensing")]
    a, b = without_timing(base[cols]), without_timing(same[cols])
    assert a.equals(b)
    assert (base["sensing"] == "fixed").all() and (same["sensing_k"] == 1).all()
    # The fixed square of radius 2: 25 window cells per step, plus the lines of sight.
    assert (base["sensing_window_cells"] == 25 * base["steps"]).all()
    assert (base["sensing_cells"] >= base["sensing_window_cells"]).all()
    assert (base["sensing_blind_steps"] == 0).all()


def test_sensing_changes_no_world(tmp_path: Path) -> None:
    rows = {
        name: run_tiny(
            tmp_path / name,
            controller=GameConfig(),
            estimator=GRUConfig(),
            episodes=8,
            env={"n_xagents": 2, **noise},
            sensing=cfg,
        )
        for name, cfg, noise in (
            ("fixed", FixedSensingConfig(), {}),
            ("periodic", PeriodicSensingConfig(k=4), {}),
            ("risk", RiskSensingConfig(r_min=0), {}),
            ("heading", HeadingSensingConfig(back=0, side=0), {}),
            ("diamond", DiamondSensingConfig(), {}),
            ("noisy", FixedSensingConfig(), {"detect_prob": 0.8, "position_noise": 0.1}),
            ("noisy risk", RiskSensingConfig(), {"detect_prob": 0.8, "position_noise": 0.1}),
        )
    }
    ref = rows["fixed"]
    for name, table in rows.items():
        assert table["map_id"].tolist() == ref["map_id"].tolist(), name
        assert table["shortest_path"].tolist() == ref["shortest_path"].tolist(), name
    assert rows["periodic"]["sensing_blind_steps"].sum() > 0
    assert rows["noisy"]["detect_prob"].eq(0.8).all()
    per_step = {n: t["sensing_cells"].sum() / t["steps"].sum() for n, t in rows.items()}
    assert per_step["periodic"] < per_step["fixed"] and per_step["heading"] < per_step["fixed"]
    assert per_step["diamond"] < per_step["fixed"]


@pytest.mark.parametrize(
    ("sensing", "needle"),
    [
        (RiskSensingConfig(r_min=5), "'sensing.r_min' must be <= sensing.r_max (2)"),
        (RiskSensingConfig(r_min=1, r_track=0), "'sensing.r_track' must be in"),
        (PeriodicSensingConfig(k=0), "'sensing.k' must be >= 1"),
        (HeadingSensingConfig(side=-1), "'sensing.side' must be >= 0"),
        (RiskSensingConfig(shape="circle"), "'sensing.shape' must be one of square, diamond"),
        (FixedSensingConfig(r_max=-1), "'sensing.r_max' must be >= 0"),
    ],
)
def test_bad_sensing_values_are_refused(sensing, needle) -> None:
    with pytest.raises(ConfigError) as err:
        validate(replace(tiny_config(), sensing=sensing))
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_the_dqn_keeps_its_fixed_window() -> None:
    with pytest.raises(ConfigError, match="controller=game or sensing=fixed"):
        validate(replace(tiny_config(), controller=DQNConfig(), sensing=PeriodicSensingConfig()))


def test_the_frontier_smoke_preset_runs_and_reports(tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    import pandas as pd

    env = {**os.environ, "HYDRA_FULL_ERROR": "0"}

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", *args], cwd=tmp_path, capture_output=True, text=True, env=env
        )

    sweep = tmp_path / "frontier"
    done = run("sabench.run", "experiment=frontier_smoke", "episodes=6", f"hydra.sweep.dir={sweep}")
    assert done.returncode == 0, done.stderr
    rep = run("sabench.report", str(sweep), "--out", str(tmp_path / "rep"), "--boot", "200")
    assert rep.returncode == 0, rep.stderr
    table = pd.read_csv(tmp_path / "rep" / "frontier.csv")
    assert len(table) == 2 * 3 * 5  # sizes x radii x policies
    assert set(table["sensing"]) == {"fixed", "periodic", "risk", "heading", "diamond"}
    assert table["pareto"].any() and (tmp_path / "rep" / "frontier.png").exists()
    fixed = table[table["sensing"] == "fixed"]
    assert (fixed.sort_values("radius").groupby("size")["cells_per_step"].diff().dropna() > 0).all()
    assert "Safety against sensing" in (tmp_path / "rep" / "README.md").read_text()
