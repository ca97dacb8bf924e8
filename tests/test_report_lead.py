"""A report leads with what was run; the paper's scorecard only where a source has a figure's
shape, or on request."""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sabench.config import HorizonSettings
from sabench.conformal.settings import ConformalConfig
from sabench.estimators import LastActionConfig
from sabench.report import compile_report, lead
from sabench.report.__main__ import main
from sabench.runner import run_job
from tests.helpers import run_tiny, tiny_config


def _radius_sweep(root: Path, radii: tuple[int, ...] = (0, 3, 7), episodes: int = 6) -> Path:
    for radius in radii:
        run_tiny(root / f"radius={radius}", radius=radius, episodes=episodes)
    return root


def test_a_plain_sweep_leads_with_what_it_varied_and_has_no_scorecard(tmp_path: Path) -> None:
    sweep = _radius_sweep(tmp_path / "sweep")
    compile_report(sweep, tmp_path / "rep", n_boot=100)
    text = (tmp_path / "rep" / "README.md").read_text()
    assert "Paper-claims scorecard" not in text and "not measured" not in text
    assert not (tmp_path / "rep" / "scorecard.csv").exists()
    start = text.index("## What was run")
    assert start < text.index("# Results of") and start < text.index("| source |")
    assert (
        f"**`{sweep}`**: 3 cells of 6 episodes each; varies radius = 0, 3, 7; fixed: controller "
        "= dijkstra, estimator = none, size = 8." in text
    )
    assert "- **radius 0 → 7** (6 pairs, same worlds): time to destination " in text
    # The known answer: the mean of the per-episode differences on the same (seed, episode).
    eps = {r: pd.read_csv(sweep / f"radius={r}" / "episodes.csv") for r in (0, 7)}
    d = (eps[7]["decision_mem_kb"] - eps[0]["decision_mem_kb"]).mean()
    changes = lead.headline(pd.concat(eps.values(), ignore_index=True), n_boot=100)
    assert changes["decision_mem_kb_diff"].iloc[0] == pytest.approx(d)
    shown = re.search(r"decision memory ([+-]?[\d.]+) KiB \[", text)
    assert shown is not None and float(shown[1]) == pytest.approx(d, rel=0.01)


def test_the_scorecard_on_request(tmp_path: Path) -> None:
    sweep = _radius_sweep(tmp_path / "sweep", episodes=3)
    out = tmp_path / "rep"
    assert main([str(sweep), "--out", str(out), "--boot", "50", "--scorecard"]) == 0
    text = (out / "README.md").read_text()
    assert "## Paper-claims scorecard" in text and (out / "scorecard.csv").exists()
    assert text.index("## What was run") < text.index("## Paper-claims scorecard")
    # Without the flag the next report drops it, and its file.
    assert main([str(sweep), "--out", str(out), "--boot", "50"]) == 0
    assert "Paper-claims scorecard" not in (out / "README.md").read_text()
    assert not (out / "scorecard.csv").exists()


def test_a_figure_shaped_source_brings_the_scorecard(tmp_path: Path) -> None:
    fig4 = tmp_path / "fig4"
    for size in (8, 10):
        for radius in (0, 2):
            run_tiny(fig4 / f"{size}-{radius}", size=size, radius=radius, episodes=3)
    plain = _radius_sweep(tmp_path / "plain", radii=(0, 2), episodes=3)
    compile_report([plain, fig4], tmp_path / "rep", n_boot=50)
    text = (tmp_path / "rep" / "README.md").read_text()
    assert "## Paper-claims scorecard" in text and (tmp_path / "rep" / "scorecard.csv").exists()
    assert "3 cells" not in text and "4 cells of 3 episodes each; varies size = 8, 10;" in text


def test_a_horizon_study_brings_the_scorecard_and_leads_with_its_trust_horizons(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # the calibration it makes goes to outputs/models
    cfg = tiny_config(
        task="horizon",
        estimator=LastActionConfig(),
        horizon_study=replace(HorizonSettings(), episodes=3),
        conformal=replace(ConformalConfig(), calibration_episodes=100),
    )
    run_job(cfg, tmp_path / "study" / "last_action", overrides=["task=horizon"])
    compile_report(tmp_path / "study", tmp_path / "rep", n_boot=50)
    text = (tmp_path / "rep" / "README.md").read_text()
    assert "## Paper-claims scorecard" in text
    assert "A horizon study (`task=horizon`) of the estimators last_action: 3 trajectories" in text
    assert "Headline: the trust horizon h* at R_max = 0.3" in text
    assert ": last_action " in text


def _episodes() -> pd.DataFrame:
    """Controllers dijkstra, game x radius 0, 3, 7 x 5 episodes; memory = radius (+1 for game)."""
    rows = [
        {
            "controller": controller,
            "estimator": "none",
            "size": 8,
            "radius": radius,
            "seed": 0,
            "episode": e,
            "map_id": f"m{e}",
            "success": True,
            "steps": 10 + e,
            "collisions": 0,
            "decision_cpu_us_per_step": 1.0,
            "decision_mem_kb": float(radius + (controller == "game")),
        }
        for controller in ("game", "dijkstra")
        for radius in (7, 0, 3)
        for e in range(5)
    ]
    return pd.DataFrame(rows)


def test_the_headline_pools_the_other_keys_and_pairs_the_episodes() -> None:
    changes = lead.headline(_episodes(), n_boot=100).set_index("key")
    radius = changes.loc["radius"]
    assert (radius["versus"], radius["value"], radius["pairs"]) == (0, 7, 10)  # last minus first
    assert radius["pooled"] == "controller" and radius["same_world"] == 1.0
    assert radius["decision_mem_kb_diff"] == 7.0
    assert (radius["decision_mem_kb_lo"], radius["decision_mem_kb_hi"]) == (7.0, 7.0)
    controller = changes.loc["controller"]
    assert (controller["versus"], controller["value"]) == ("dijkstra", "game")  # names: vs first
    assert controller["decision_mem_kb_diff"] == 1.0 and controller["pairs"] == 15
    assert controller["time_to_destination_diff"] == 0.0


def test_a_large_pool_is_resampled_block_by_block(monkeypatch: pytest.MonkeyPatch) -> None:
    d = np.random.default_rng(0).normal(1.0, 1.0, size=500)
    whole = lead.pooled_ci(d, np.random.default_rng(1), n_boot=400)
    monkeypatch.setattr(lead, "BLOCK_DRAWS", 1000)  # two resamples a block
    blocks = lead.pooled_ci(d, np.random.default_rng(1), n_boot=400)
    assert whole[0] < d.mean() < whole[1] and blocks[0] < d.mean() < blocks[1]
    assert blocks == pytest.approx(whole, abs=0.03)
    assert lead.pooled_ci(np.array([2.0, np.nan, 2.0]), np.random.default_rng(0)) == (2.0, 2.0)


def test_switching_an_option_pairs_over_its_own_keys() -> None:
    # Sensing: fixed (no k) beside periodic with k = 2 and 4; memory = 1 for fixed, k for periodic.
    base = _episodes().query("controller == 'dijkstra' and radius == 3")
    parts = [
        base.assign(**{"sensing.name": '"fixed"', "sensing.k": "-", "decision_mem_kb": 1.0}),
        *(
            base.assign(**{"sensing.name": '"periodic"', "sensing.k": str(k)}).assign(
                decision_mem_kb=float(k)
            )
            for k in (2, 4)
        ),
    ]
    episodes = pd.concat(parts, ignore_index=True)
    changes = lead.headline(episodes, n_boot=50).set_index("key")
    name = changes.loc["sensing.name"]
    assert (name["versus"], name["value"]) == ('"fixed"', '"periodic"')
    assert name["pairs"] == 10 and name["decision_mem_kb_diff"] == 2.0  # (2 + 4) / 2 - 1
    k = changes.loc["sensing.k"]
    assert (k["versus"], k["value"], k["pairs"]) == ("2", "4", 5)  # among the jobs that set it
    assert k["decision_mem_kb_diff"] == 2.0
    assert lead.values_text(episodes["sensing.k"]) == "2, 4 (where set)"
    assert lead.values_text(pd.Series(range(8))) == "0..7"
    assert lead.values_text(pd.Series(['"fixed"', '"risk"'])) == "fixed, risk"


def test_the_reference_option_comes_first() -> None:
    episodes = _episodes().query("radius == 0").drop(columns="controller")
    estimators = pd.concat(
        [episodes.assign(estimator=e) for e in ("gru", "none", "kalman")], ignore_index=True
    )
    changes = lead.headline(estimators, n_boot=50)
    assert set(changes["versus"]) == {"none"} and list(changes["value"]) == ["gru", "kalman"]


def test_one_comparison_has_one_interval_in_the_report() -> None:
    """With no other key swept, the headline's pairs are those of the key's paired table: the
    same interval in both places (one bootstrap draw per comparison)."""
    from sabench.report.sweep import paired_over

    episodes = _episodes().query("controller == 'game'").drop(columns="controller")
    rng = np.random.default_rng(3)
    episodes = episodes.assign(collisions=rng.integers(0, 3, size=len(episodes)).astype(float))
    head = lead.headline(episodes, n_boot=200).set_index("key").loc["radius"]
    table = paired_over(episodes, "radius", n_boot=200)
    row = table[table["value"] == head["value"]].iloc[0]
    assert head["pooled"] == ""
    assert (head["collisions_lo"], head["collisions_hi"]) == (
        row["collisions_diff_lo"],
        row["collisions_diff_hi"],
    )
    assert head["collisions_lo"] < head["collisions_hi"]
