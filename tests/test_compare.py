"""``sabench.compare``: which rows of two result tables differ, and columns left out on request."""

from __future__ import annotations

import pandas as pd

from sabench.compare import _differ


def table(**changes: list[object]) -> pd.DataFrame:
    base: dict[str, list[object]] = {
        "episode": [0, 1, 2, 3, 4],
        "steps": [10, 11, 12, 13, 14],
        "decision_mem_kb": [1.0, 1.0, 1.0, 1.0, 1.0],
    }
    return pd.DataFrame({**base, **changes})


def test_the_differing_episodes_are_counted_and_named() -> None:
    why = _differ(table(), table(steps=[10, 99, 12, 98, 14]))
    assert "2 of 5 rows differ (episodes 1, 3) in steps" in why
    assert "column steps differs first in row 1: 11 (baseline) vs 99 (new)" in why
    assert _differ(table(), table()) == ""


def test_every_differing_column_is_listed() -> None:
    why = _differ(table(), table(steps=[10, 99, 12, 13, 14], decision_mem_kb=[2.0] * 5))
    assert "5 of 5 rows differ" in why and "in steps, decision_mem_kb" in why
    # Left out (what --ignore does before comparing), only the outcome column counts.
    a, b = table().drop(columns="decision_mem_kb"), table(decision_mem_kb=[2.0] * 5)
    assert _differ(a, b.drop(columns="decision_mem_kb")) == ""


def _sides(tmp_path, **b_changes):
    from sabench.controllers import DijkstraConfig, GameConfig
    from tests.helpers import run_tiny

    for radius in (0, 2):
        run_tiny(tmp_path / "A" / f"radius={radius}", controller=DijkstraConfig(), radius=radius)
        changes = {"controller": GameConfig(), "radius": radius, **b_changes}
        run_tiny(tmp_path / "B" / f"radius={radius}", **changes)
    return tmp_path / "A", tmp_path / "B"


def test_paired_compare_matches_cells_and_episodes(tmp_path) -> None:
    from sabench.compare import differences, main, paired

    a, b = _sides(tmp_path)
    table = paired(a, b, n_boot=200)
    assert sorted(table["radius"]) == [0, 2]
    assert (table["pairs"] > 0).all()
    # Radius 0: the game controller sees nothing, so it walks the shortest path as dijkstra does.
    blind = table[table["radius"] == 0].iloc[0]
    assert blind["steps_diff"] == 0 and blind["collisions_diff"] == 0
    from sabench.compare import _navigation_jobs

    diff = differences(_navigation_jobs(a), _navigation_jobs(b))
    assert diff["controller.name"] == ("dijkstra", "game")
    out = tmp_path / "cmp"
    assert main([str(a), str(b), "--out", str(out), "--boot", "100"]) == 0
    text = (out / "paired.md").read_text()
    assert "`controller.name`: 'dijkstra' -> 'game'" in text and "| radius | pairs |" in text
    assert len(pd.read_csv(out / "paired.csv")) == 2


def test_paired_compare_refuses_other_worlds(tmp_path, capsys) -> None:
    from sabench.compare import main

    a, b = _sides(tmp_path, env={"obstacle_density": 0.25})
    assert main([str(a), str(b), "--out", str(tmp_path / "cmp")]) == 2
    err = capsys.readouterr().err
    assert "not the same world" in err and "env.obstacle_density" in err and "\n" not in err[:-1]
    assert not (tmp_path / "cmp").exists()


def test_cells_of_one_side_only_are_named(tmp_path, capsys) -> None:
    from sabench.compare import left_out, main
    from sabench.controllers import DijkstraConfig, GameConfig
    from tests.helpers import run_tiny

    a, b = _sides(tmp_path)
    run_tiny(a / "radius=4", controller=DijkstraConfig(), radius=4)
    for radius in (5, 10):  # 10 after 5: in the sweep's order, not the folders'
        run_tiny(b / f"radius={radius}", controller=GameConfig(), radius=radius)
    assert left_out(a, b) == [
        "radius=4 (only in A)",
        "radius=5 (only in B)",
        "radius=10 (only in B)",
    ]
    out = tmp_path / "cmp"
    assert main([str(a), str(b), "--out", str(out), "--boot", "50"]) == 0
    line = (
        f"**Left out**, no cell to pair with on the other side (A: `{a}`, B: `{b}`): "
        "radius=4 (only in A); radius=5 (only in B); radius=10 (only in B)."
    )
    assert line in (out / "paired.md").read_text()
    assert line in capsys.readouterr().out
    assert sorted(pd.read_csv(out / "paired.csv")["radius"]) == [0, 2]
    # Nothing left out: no such line.
    assert main([str(a), str(a), "--out", str(tmp_path / "same"), "--boot", "50"]) == 0
    assert "Left out" not in (tmp_path / "same" / "paired.md").read_text()


def test_the_paired_table_writes_plain_signed_decimals() -> None:
    from pathlib import Path

    from sabench.compare import paired_markdown

    row = {"radius": 3, "pairs": 100, "steps_diff": 0.00004, "steps_lo": -0.00002}
    row |= {"steps_hi": 0.0001, "decision_cpu_us_per_step_diff": 1234.5}
    row |= {"decision_cpu_us_per_step_lo": 1100.0, "decision_cpu_us_per_step_hi": 1400.0}
    text = paired_markdown(pd.DataFrame([row]), {}, Path("A"), Path("B"))
    assert "| 3 | 100 | +0.00004 [-0.00002, +0.0001] | +1234 [+1100, +1400] |" in text


def test_sweeping_an_option_pairs_cells_by_the_option_alone(tmp_path) -> None:
    """Each side sweeps the estimator (last_action, kalman): the cells are the options, not
    every key that one option has and the other lacks."""
    from sabench.compare import main, paired
    from sabench.controllers import GameConfig
    from sabench.estimators import KalmanConfig, LastActionConfig
    from tests.helpers import run_tiny

    for side, radius in (("A", 2), ("B", 3)):
        for name, estimator in (("last_action", LastActionConfig()), ("kalman", KalmanConfig())):
            run_tiny(
                tmp_path / side / f"estimator={name}",
                controller=GameConfig(),
                estimator=estimator,
                radius=radius,
            )
    table = paired(tmp_path / "A", tmp_path / "B", n_boot=50)
    keys = [c for c in table.columns if c == "pairs" or not c.endswith(("_a", "_b", "_diff"))]
    keys = [k for k in keys if not k.endswith(("_lo", "_hi"))]
    assert keys == ["estimator.name", "pairs"]
    assert sorted(table["estimator.name"]) == ["kalman", "last_action"]
    assert main([str(tmp_path / "A"), str(tmp_path / "B"), "--out", str(tmp_path / "c")]) == 0
    assert "estimator.process_var" not in (tmp_path / "c" / "paired.md").read_text()
