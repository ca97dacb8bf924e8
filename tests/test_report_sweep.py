"""A report for any sweep: the results table, the headline figure and paired differences."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from sabench.report import compile_report
from sabench.report.sweep import ordered_values, paired_over, swept_keys
from tests.helpers import run_tiny

PNG = b"\x89PNG\r\n\x1a\n"


def test_a_radius_sweep_gets_its_table_figure_and_paired_differences(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    for radius in (7, 0, 3):
        run_tiny(sweep / f"radius={radius}", radius=radius, episodes=8)
    compile_report(sweep, tmp_path / "rep", n_boot=100)
    text = (tmp_path / "rep" / "README.md").read_text()
    assert "No navigation or horizon results" not in text
    assert "## Results" in text and "| dijkstra | none | 8 | 3 | 8 | ok |" in text
    assert "## Against radius (0, 3, 7)" in text
    assert "![headline metrics against radius](sweep_radius.png)" in text
    assert (tmp_path / "rep" / "sweep_radius.png").read_bytes().startswith(PNG)
    pairs = pd.read_csv(tmp_path / "rep" / "paired_sweep.csv")
    assert pairs["value"].tolist() == [3, 7] and set(pairs["versus"]) == {0}
    assert (pairs["pairs"] == 8).all() and (pairs["same_world"] == 1.0).all()
    # The known answer: the mean of the per-episode differences on the same (seed, episode).
    eps = {r: pd.read_csv(sweep / f"radius={r}" / "episodes.csv") for r in (0, 7)}
    d = eps[7]["decision_mem_kb"] - eps[0]["decision_mem_kb"]
    row = pairs.set_index("value").loc[7]
    assert row["decision_mem_kb_diff"] == pytest.approx(d.mean(), rel=1e-5)
    assert row["decision_mem_kb_diff_lo"] <= row["decision_mem_kb_diff"]
    assert row["decision_mem_kb_diff"] <= row["decision_mem_kb_diff_hi"]
    assert "| 7 | 0 | 8 | 100% |" in text


def test_a_sweep_over_any_key_gets_its_section(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    for n in (1, 2):
        run_tiny(sweep / f"n={n}", env={"n_xagents": n}, episodes=6)
    compile_report(sweep, tmp_path / "rep", n_boot=100)
    text = (tmp_path / "rep" / "README.md").read_text()
    assert "## Against n_xagents (1, 2)" in text
    assert "Paired: each n_xagents minus n_xagents = 1" in text
    assert (tmp_path / "rep" / "sweep_n_xagents.png").read_bytes().startswith(PNG)


def test_a_figure_shaped_sweep_keeps_its_figure_sections(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    for size in (8, 10):
        for radius in (0, 2):
            run_tiny(sweep / f"{size}-{radius}", size=size, radius=radius, episodes=3)
    compile_report(sweep, tmp_path / "rep", n_boot=50)
    text = (tmp_path / "rep" / "README.md").read_text()
    assert "## Fig. 4 analogue" in text
    assert "## Against" not in text


def _episodes() -> pd.DataFrame:
    """Two controllers x radius 0, 3 x 4 episodes, rows shuffled; radius 3 adds 2 + episode."""
    rows = []
    for controller in ("dijkstra", "game"):
        for radius in (3, 0):
            for episode in range(4):
                rows.append(
                    {
                        "job": f"{controller}-{radius}",
                        "controller": controller,
                        "estimator": "none",
                        "size": 8,
                        "radius": radius,
                        "seed": 0,
                        "episode": episode,
                        "map_id": f"m{episode}" if episode < 3 or radius == 0 else "other",
                        "success": episode != 1 or radius == 0,
                        "steps": 10 + episode + (2 + episode if radius == 3 else 0),
                        "collisions": 0,
                        "decision_cpu_us_per_step": 1.0,
                        "decision_mem_kb": 1.0 + radius,
                    }
                )
    return pd.DataFrame(rows).sample(frac=1.0, random_state=0)


def test_paired_over_a_key_matches_the_same_episodes() -> None:
    episodes = _episodes()
    assert swept_keys(episodes) == ["controller", "radius"]
    pairs = paired_over(episodes, "radius", n_boot=200)
    assert pairs["controller"].tolist() == ["dijkstra", "game"]
    row = pairs.iloc[0]
    assert row["value"] == 3 and row["versus"] == 0 and row["pairs"] == 4
    assert row["same_world"] == 0.75  # episode 3 drew another world at radius 3
    # Time to destination over the pairs where both succeeded: episodes 0, 2, 3 -> 2, 4, 5.
    assert row["time_to_destination_pairs"] == 3
    assert row["time_to_destination_diff"] == pytest.approx(11 / 3)
    assert row["decision_mem_kb_diff"] == 3.0
    assert (row["decision_mem_kb_diff_lo"], row["decision_mem_kb_diff_hi"]) == (3.0, 3.0)


def test_the_first_value_of_a_key() -> None:
    assert ordered_values(pd.Series([7, 0, 3])) == [0, 3, 7]
    assert ordered_values(pd.Series(["10.0", "2.5"])) == ["2.5", "10.0"]  # config values as text
    controllers = pd.Series(["game", "dqn", "dijkstra"], name="controller")
    assert ordered_values(controllers) == ["dijkstra", "dqn", "game"]
