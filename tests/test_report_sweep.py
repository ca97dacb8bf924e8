"""A report for any sweep: the results table, the headline figure and paired differences."""

from __future__ import annotations

import io
import json
import warnings
from pathlib import Path

import matplotlib.pyplot as plt
import pandas as pd
import pytest

from sabench.perception import IndependentPerceptionConfig, SharedPerceptionConfig
from sabench.report import compile_report
from sabench.report.aggregate import summarize
from sabench.report.collect import Job, varying_settings
from sabench.report.sweep import (
    HEADLINE,
    draw,
    ordered_values,
    paired_over,
    sweep_section,
    swept_keys,
)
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


def _job(root: Path, name: str, **groups: dict[str, object]) -> Job:
    """A complete job folder whose metadata.json holds the config ``groups`` (by hand)."""
    (root / name).mkdir(parents=True)
    config = {"size": 8, "radius": 2, "env": {"n_oagents": 2}, **groups}
    (root / name / "metadata.json").write_text(json.dumps({"config": config}))
    return Job(root / name, "complete", [name])


def test_an_options_own_keys_vary_only_within_that_option(tmp_path: Path) -> None:
    perception = [
        _job(tmp_path, "independent", perception={"name": "independent"}),
        _job(tmp_path, "shared", perception={"name": "shared", "range": 5, "budget_cells": None}),
    ]
    settings = varying_settings(perception)
    assert settings["independent"] == {"perception.name": '"independent"'}
    assert settings["shared"] == {"perception.name": '"shared"'}
    # Sensing likewise; two values of the periodic option's own k split its cells.
    sensing = [
        _job(tmp_path, "fixed", sensing={"name": "fixed", "r_max": None}),
        _job(tmp_path, "k2", sensing={"name": "periodic", "r_max": None, "k": 2}),
        _job(tmp_path, "k4", sensing={"name": "periodic", "r_max": None, "k": 4}),
    ]
    settings = varying_settings(sensing)
    assert set(settings["k2"]) == {"sensing.name", "sensing.k"}
    assert settings["fixed"]["sensing.k"] == "-" and settings["k4"]["sensing.k"] == "4"


def test_sweeping_the_perception_group_makes_no_fake_sweeps(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    for name, perception in (
        ("independent", IndependentPerceptionConfig()),
        ("shared", SharedPerceptionConfig()),
    ):
        run_tiny(sweep / name, perception=perception, env={"n_oagents": 2}, episodes=4)
    compile_report(sweep, tmp_path / "rep", n_boot=50)
    text = (tmp_path / "rep" / "README.md").read_text()
    assert "## Against perception (independent, shared)" in text
    assert '"independent"' not in text and '"shared"' not in text  # values as the user typed
    assert "perception.range" not in text and "perception.budget_cells" not in text
    assert not list((tmp_path / "rep").glob("sweep_perception.r*.png"))
    # One m (2): the team section is a table, with no line against m.
    assert "## Many o-agents: collisions and time\n" in text
    assert not (tmp_path / "rep" / "team_collisions.png").exists()


def test_a_sweep_whose_keys_have_no_pairs_is_still_reported(tmp_path: Path) -> None:
    # An option's own setting beside the option's name: no two cells share the other keys.
    episodes = _episodes().query("controller == 'game'")
    episodes = episodes.assign(
        **{
            "sensing.name": episodes["radius"].map({0: "fixed", 3: "periodic"}),
            "sensing.k": episodes["radius"].map({0: "-", 3: "4"}),
        }
    ).drop(columns="radius")
    episodes["radius"] = 2
    summary = summarize(episodes, n_boot=20)
    text, pairs = sweep_section(episodes, summary, tmp_path, "", n_boot=20)
    assert pairs.empty and "## Against sensing (fixed, periodic)" in text


def _summary(cells: int) -> pd.DataFrame:
    """A summary of a sweep over ``estimator`` beside ``cells`` long-named settings."""
    rows = []
    for j in range(cells):
        for i, estimator in enumerate(("goal", "gru", "kalman")):
            row: dict[str, object] = {
                "estimator": estimator,
                "size": 15 + j,
                "trust_horizon": j % 9,
                "controller.belief": f'"distribution-{j}"',
                "trust.source": '"auto"' if j % 2 else "-",
            }
            for metric, _ in HEADLINE:
                mean = 10.0 + i + j
                row[f"{metric}_mean"] = mean
                row[f"{metric}_lo"], row[f"{metric}_hi"] = mean - 1, mean + 1
            rows.append(row)
    return pd.DataFrame(rows)


@pytest.mark.parametrize("cells", [2, 30])
def test_the_legend_is_below_the_panels_and_hides_no_point(cells: int) -> None:
    fig = draw(_summary(cells), "estimator")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # "axes sizes collapsed to zero" among them
            fig.savefig(io.BytesIO(), format="png", dpi=80)
        assert len(fig.legends) == 1 and all(ax.get_legend() is None for ax in fig.axes)
        renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
        legend = fig.legends[0].get_window_extent(renderer)
        assert len(fig.legends[0].get_texts()) == cells
        for ax in fig.axes:
            box = ax.get_window_extent(renderer)
            assert box.height > 50 and box.width > 50  # the panels keep their size
            assert not legend.overlaps(box)
    finally:
        plt.close(fig)
