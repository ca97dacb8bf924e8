"""The paired effect of sharing (sabench.report.sharing): pairs, differences, verdicts."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sabench.report import sharing

N = 400


def _episodes(effect: float, share: str = "detections", seed: int = 0) -> pd.DataFrame:
    """Independent and shared perception on the same N episodes of 4 o-agents: shared has
    ``effect`` more o–x collisions per episode, paired episode by episode."""
    rng = np.random.default_rng(seed)
    base = rng.poisson(2.0, N).astype(float)
    common = {
        "controller": "game",
        "estimator": "gru",
        "size": 15,
        "radius": 1,
        "n_oagents": 4,
        "seed": 0,
        "episode": np.arange(N),
        "map_id": [f"m{i}" for i in range(N)],
        "success": True,
        "steps": 30,
        "collisions_oagent": 0.0,
        "csr": 1.0,
        "isr": 1.0,
        "makespan": 30.0,
        "sum_of_costs": 120.0,
    }
    ind = pd.DataFrame(
        {
            **common,
            "perception": "independent",
            "collisions_agent": base,
            "comm_cells_sent": 0.0,
            "comm_cells_new": 0.0,
        }
    )
    sh = pd.DataFrame(
        {
            **common,
            "perception": "shared",
            "perception_range": 8,
            "perception_share": share,
            "collisions_agent": base + effect,
            "comm_cells_sent": 50.0,
            "comm_cells_new": 20.0,
        }
    )
    return pd.concat([ind, sh], ignore_index=True)


def test_paired_difference_and_verdict() -> None:
    table = sharing.sharing_table(_episodes(-0.5), n_boot=500)
    (row,) = table.to_dict("records")
    assert row["pairs"] == N
    assert row["collisions_agent_diff"] == pytest.approx(-0.5)
    # Pairs differ by exactly -0.5 each: the paired CI is that point, whatever the spread of
    # the episodes (an unpaired comparison would not be).
    assert row["collisions_agent_diff_lo"] == pytest.approx(-0.5)
    assert row["collisions_agent_diff_hi"] == pytest.approx(-0.5)
    assert sharing.verdict(pd.Series(row)) == "fewer"
    assert row["comm_cells_sent_mean"] == 50.0


def test_no_effect_says_what_it_could_detect() -> None:
    eps = _episodes(0.0)
    noise = np.random.default_rng(1).choice([-1.0, 0.0, 1.0], N)
    shared = eps["perception"] == "shared"
    eps.loc[shared, "collisions_agent"] += noise
    (row,) = sharing.sharing_table(eps, n_boot=500).to_dict("records")
    assert row["collisions_agent_diff_lo"] < 0 < row["collisions_agent_diff_hi"]
    sd = np.std(noise, ddof=1)
    assert row["collisions_agent_mde"] == pytest.approx(2.801585 * sd / np.sqrt(N), rel=1e-4)
    assert sharing.verdict(pd.Series(row)).startswith("none detected (80% power: ±")


def test_each_shared_setting_is_its_own_row() -> None:
    both = pd.concat(
        [_episodes(-0.5), _episodes(0.5, "tracks").query("perception == 'shared'")],
        ignore_index=True,
    )
    table = sharing.sharing_table(both, n_boot=200).set_index("perception_share")
    assert table.loc["detections", "collisions_agent_diff"] == pytest.approx(-0.5)
    assert table.loc["tracks", "collisions_agent_diff"] == pytest.approx(0.5)


def test_a_broken_pairing_is_refused() -> None:
    eps = _episodes(0.0)
    eps.loc[eps.index[-1], "map_id"] = "another world"
    with pytest.raises(ValueError, match="different worlds"):
        sharing.sharing_table(eps, n_boot=100)


def test_applies_only_to_both_perceptions(tmp_path) -> None:
    eps = _episodes(0.0)
    assert sharing.applies(eps)
    assert not sharing.applies(eps[eps["perception"] == "shared"])
    text = sharing.sharing_section(eps, tmp_path, "", n_boot=100)
    assert "paired effect of sharing" in text and (tmp_path / "sharing.csv").exists()
