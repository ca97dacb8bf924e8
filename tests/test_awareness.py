"""The value-of-awareness study: regimes as a config group, the paired table and its checks."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sabench.report import awareness
from sabench.report.collect import Job

ROOT = Path(__file__).resolve().parents[1]


def _job(tmp: Path, name: str, estimator: str, budget: float | None, belief: str) -> Job:
    path = tmp / name
    path.mkdir()
    config = {
        "estimator": {"name": estimator},
        "controller": {"name": "game", "max_risk": budget, "belief": belief},
    }
    (path / "metadata.json").write_text(json.dumps({"config": config}))
    return Job(path, "complete")


def _episodes(job: Job, estimator: str, collisions: list[int], steps: list[int], **regime):
    n = len(collisions)
    row = {"radius": 3, "sensing": "fixed", "sensing_k": np.nan, "detect_prob": 1.0}
    row |= {"sensing_delay": 0, "size": 15, "seed": 0, "controller": "game"}
    row |= regime
    return pd.DataFrame(
        {
            **{k: [v] * n for k, v in row.items()},
            "job": job.name,
            "estimator": estimator,
            "episode": range(n),
            "collisions_agent": collisions,
            "steps": steps,
        }
    )


def test_regime_labels() -> None:
    assert awareness.regime_label(3, "fixed", "", 1.0, 0) == "fixed, r=3"
    assert awareness.regime_label(3, "periodic", 2.0, 1.0, 0) == "periodic k=2, r=3"
    assert awareness.regime_label(1, "fixed", "", 0.8, 0) == "detect_prob 0.8, r=1"
    assert awareness.regime_label(3, "fixed", "", 1.0, 1) == "delay 1, r=3"


def test_each_estimator_pairs_with_none_of_its_own_regime_and_budget(tmp_path: Path) -> None:
    """Known answers: differences per episode, the oracle share, the budget and the regime
    keeping none cells apart (a none of another regime or budget is never the twin)."""
    jobs, frames = [], []
    cells = [
        # (name, estimator, budget, regime, collisions, steps)
        ("n9", "none", None, {}, [1, 1, 1, 0], [10, 10, 10, 10]),
        ("g9", "gru", None, {}, [0, 0, 1, 0], [11, 10, 10, 9]),
        ("o9", "oracle", None, {}, [0, 0, 0, 0], [10, 10, 10, 10]),
        ("n5", "none", 0.05, {}, [0, 0, 0, 0], [12, 12, 12, 12]),
        ("g5", "gru", 0.05, {}, [0, 0, 0, 0], [11, 11, 11, 11]),
        ("np", "none", None, {"sensing": "periodic", "sensing_k": 2.0}, [2, 2, 2, 2], [9] * 4),
        ("gp", "gru", None, {"sensing": "periodic", "sensing_k": 2.0}, [1, 1, 1, 1], [9] * 4),
    ]
    for name, est, budget, regime, col, steps in cells:
        job = _job(tmp_path, name, est, budget, "distribution")
        jobs.append(job)
        frames.append(_episodes(job, est, col, steps, **regime))
    episodes = pd.concat(frames, ignore_index=True)
    assert awareness.applies(episodes, jobs)
    out = awareness.table(episodes, jobs, seed=0, n_boot=200).set_index(
        ["regime", "estimator", "budget"]
    )
    gru9 = out.loc[("fixed, r=3", "gru", "eq. 9")]
    assert gru9.collisions == 0.25 and gru9.collisions_diff == pytest.approx(-0.5)
    assert gru9.steps_diff == pytest.approx(0.0) and gru9.paired == 4
    # the oracle's benefit is 0.75 and its CI lies below 0: the gru earns two thirds of it
    assert out.loc[("fixed, r=3", "oracle", "eq. 9")].collisions_diff_hi < 0
    assert gru9.oracle_share == pytest.approx(2 / 3)
    gru5 = out.loc[("fixed, r=3", "gru", "0.05")]
    assert gru5.collisions_diff == 0.0 and gru5.steps_diff == pytest.approx(-1.0)
    assert np.isnan(gru5.oracle_share)  # no oracle under that budget
    periodic = out.loc[("periodic k=2, r=3", "gru", "eq. 9")]
    assert periodic.collisions_diff == pytest.approx(-1.0)
    assert out.loc[("fixed, r=3", "none", "eq. 9")].belief == "-"


def test_results_without_the_sensor_columns_read_as_their_defaults(tmp_path: Path) -> None:
    """Episodes written before sensing, detect_prob and sensing_delay were columns."""
    a, b = _job(tmp_path, "a", "none", None, "distribution"), _job(tmp_path, "b", "gru", 0.05, "x")
    episodes = pd.concat(
        [_episodes(a, "none", [0, 1], [9, 9]), _episodes(b, "gru", [0, 0], [9, 9])]
    )
    episodes = episodes.drop(columns=["sensing", "sensing_k", "detect_prob", "sensing_delay"])
    assert not awareness.applies(episodes, [a, b])  # one regime; the none has no budget


def test_one_regime_and_one_budget_is_no_awareness_study(tmp_path: Path) -> None:
    """Then the plain evidence against none is the report's (its pairing is unambiguous)."""
    a, b = _job(tmp_path, "a", "none", None, "distribution"), _job(tmp_path, "b", "gru", None, "x")
    episodes = pd.concat(
        [_episodes(a, "none", [0, 1], [9, 9]), _episodes(b, "gru", [0, 0], [9, 9])]
    )
    assert not awareness.applies(episodes, [a, b])


def _row(**values: object) -> dict[str, object]:
    base: dict[str, object] = {
        "regime": "fixed, r=3",
        "size": 15,
        "estimator": "gru",
        "budget": "0.05",
        "belief": "distribution",
        "seed": 0,
        "episodes": 2000,
        "paired": 2000,
        "collisions": 0.001,
        "collisions_diff": 0.0,
        "collisions_diff_lo": -0.002,
        "collisions_diff_hi": 0.002,
        "steps": 10.5,
        "steps_diff": -0.3,
        "steps_diff_lo": -0.4,
        "steps_diff_hi": -0.2,
        "oracle_share": float("nan"),
    }
    return {**base, **values}


def test_the_fixed_check_is_chosen_on_one_seed_and_confirmed_on_the_other() -> None:
    out = pd.DataFrame(
        [
            _row(),
            _row(estimator="goal", steps_diff=-0.5),  # faster, but not as safe
            _row(estimator="goal", collisions_diff_hi=0.009),
            _row(seed=1),
        ]
    )
    out = out.drop(index=1).reset_index(drop=True)
    (check,) = awareness.checks(out)
    assert check.verdict == "confirmed" and check.choice.startswith("gru")
    out.loc[out["seed"] == 1, "steps_diff_hi"] = 0.1  # not faster on the second seed
    assert awareness.checks(out)[0].verdict == "not confirmed"
    only = out[out["seed"] == 0]
    assert awareness.checks(only)[0].verdict == "selection only (one seed)"
    unsafe = only.assign(collisions_diff_hi=0.006)
    assert awareness.checks(unsafe)[0].verdict == "not met"


def test_the_periodic_check_needs_the_midpoint_to_the_oracle() -> None:
    periodic = {"regime": "periodic k=2, r=3", "budget": "0.01"}
    rows = [
        # none 0.047, oracle 0.011: midpoint 0.029
        _row(
            **periodic,
            collisions=0.025,
            collisions_diff=-0.022,
            collisions_diff_hi=-0.01,
            steps_diff=0.4,
        ),
        _row(**periodic, estimator="oracle", collisions=0.011, collisions_diff=-0.036),
    ]
    (check,) = awareness.checks(pd.DataFrame(rows))
    assert check.verdict == "selection only (one seed)"
    rows[0]["collisions"], rows[0]["collisions_diff"] = 0.030, -0.017  # above the midpoint
    assert awareness.checks(pd.DataFrame(rows))[0].verdict == "not met"
    rows[0]["collisions"], rows[0]["collisions_diff"] = 0.025, -0.022
    assert awareness.checks(pd.DataFrame(rows))[0].verdict == "selection only (one seed)"
    rows[0]["steps_diff"] = 0.6  # too slow
    assert awareness.checks(pd.DataFrame(rows))[0].verdict == "not met"


def test_the_smoke_study_runs_and_reports(tmp_path: Path) -> None:
    """experiment=awareness_smoke end to end: jobs per regime, estimator and budget, then the
    report's awareness.csv and figure, each estimator paired with its none."""
    sweep, report = tmp_path / "sweep", tmp_path / "report"
    run = [sys.executable, "-m", "sabench.run", "experiment=awareness_smoke", "episodes=12"]
    subprocess.run([*run, "progress=false", f"hydra.sweep.dir={sweep}"], cwd=ROOT, check=True)
    jobs = sorted(p.name for p in sweep.iterdir() if (p / "episodes.csv").exists())
    assert len(jobs) == 12 and any("regime=periodic_k2" in j for j in jobs)
    subprocess.run(
        [sys.executable, "-m", "sabench.report", str(sweep), "--out", str(report)],
        cwd=ROOT,
        check=True,
    )
    table = pd.read_csv(report / "awareness.csv")
    assert set(table["regime"]) == {"fixed, r=3", "periodic k=2, r=3"}
    assert set(table["budget"].astype(str)) == {"eq. 9", "0.05"}
    assert (report / "awareness.png").stat().st_size > 10_000
    est = table[table["estimator"] != "none"]
    assert (est["paired"] == 12).all() and est["collisions_diff"].notna().all()
    assert "The value of awareness" in (report / "README.md").read_text()
    assert not (report / "trust_evidence.csv").exists()
