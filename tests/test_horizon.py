"""``task=horizon`` end to end, as a user types it: the sweep, the report, the refusals."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import pytest

ESTIMATORS = ("stationary", "last_action", "oracle", "kalman")
COLUMNS = [
    "estimator",
    "horizon",
    *[
        f"{name}{suffix}"
        for name in (
            "action_accuracy",
            "cell_accuracy",
            "manhattan_error",
            "p_hit",
            "p_near",
            "p_miss",
            "risk",
        )
        for suffix in ("", "_lo", "_hi")
    ],
    "rollout_cpu_us",
    "memory_kb",
]
PNG = b"\x89PNG\r\n\x1a\n"


def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "HYDRA_FULL_ERROR": "0"}
    return subprocess.run(
        [sys.executable, "-m", *args], cwd=cwd, capture_output=True, text=True, env=env, timeout=300
    )


@dataclass
class Study:
    root: Path
    sweep: Path
    report: Path
    tables: dict[str, pd.DataFrame]


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> Study:
    root = tmp_path_factory.mktemp("horizon")
    sweep = root / "sweep"
    done = _run(
        "sabench.run",
        "task=horizon",
        "-m",
        f"estimator={','.join(ESTIMATORS)}",
        "size=8",
        "horizon_study.episodes=4",
        "conformal.calibration_episodes=300",
        f"hydra.sweep.dir={sweep}",
        cwd=root,
    )
    assert done.returncode == 0, done.stderr
    report = _run("sabench.report", str(sweep), "--out", str(root / "rep"), cwd=root)
    assert report.returncode == 0, report.stderr
    tables = {}
    for job in sorted(p for p in sweep.iterdir() if p.is_dir()):
        table = pd.read_csv(job / "horizons.csv")
        # One row per method and horizon; the accuracy columns repeat across methods.
        tables[str(table["estimator"].iloc[0])] = table[table["method"] == "split"].reset_index(
            drop=True
        )
    return Study(root, sweep, root / "rep", tables)


def test_every_job_wrote_its_horizon_table(study: Study) -> None:
    assert sorted(study.tables) == sorted(ESTIMATORS)
    for name, table in study.tables.items():
        assert set(COLUMNS) <= set(table.columns), set(COLUMNS) - set(table.columns)
        assert table["horizon"].tolist() == list(range(1, 11))
        assert (table["estimator"] == name).all()
        for col in ("action_accuracy", "cell_accuracy", "p_hit", "p_near", "p_miss", "risk"):
            assert table[col].between(0, 1).all(), (name, col)
            assert (table[f"{col}_lo"] <= table[col] + 1e-9).all(), (name, col)
            assert (table[col] <= table[f"{col}_hi"] + 1e-9).all(), (name, col)
        events = table["p_hit"] + table["p_near"] + table["p_miss"]
        assert events.tolist() == pytest.approx([1.0] * 10)
        risk = 0.5 * table["p_near"] + table["p_miss"]  # default severities 0, 0.5, 1
        assert table["risk"].tolist() == pytest.approx(risk.tolist())
        assert table["cell_accuracy"].tolist() == pytest.approx(table["p_hit"].tolist())
        assert (table["episodes"] == 4).all()
        assert (table["rollout_cpu_us"] > 0).all() and (table["memory_kb"] > 0).all()


def test_every_job_scored_its_calibrated_regions(study: Study) -> None:
    for job in (p for p in study.sweep.iterdir() if p.is_dir()):
        table = pd.read_csv(job / "horizons.csv")
        assert sorted(set(table["method"])) == ["adaptive", "split"]
        for _, by in table.groupby("method"):
            assert by["horizon"].tolist() == list(range(1, 11))
            assert by["coverage"].between(0, 1).all()
            assert (by["coverage_lo"] <= by["coverage"] + 1e-9).all()
            assert (by["region_cells"] >= 0).all()
        # Accuracy does not depend on the method.
        split, adaptive = (table[table["method"] == m].reset_index() for m in ("split", "adaptive"))
        assert split["cell_accuracy"].tolist() == adaptive["cell_accuracy"].tolist()
        joint = pd.read_csv(job / "coverage_joint.csv")
        assert joint["method"].tolist() == ["split", "adaptive"]
        assert joint["level"].tolist() == pytest.approx([0.9, 0.9])
        meta = json.loads((job / "metadata.json").read_text())["conformal"]
        assert meta["calibration"].startswith("calib-") and len(meta["thresholds_split"]) == 10
    coverage = pd.read_csv(study.report / "coverage.csv")
    assert sorted(set(coverage["estimator"])) == sorted(ESTIMATORS)
    assert (study.report / "fig_coverage.png").read_bytes()[:8] == PNG
    # With the test world the calibration's own, coverage sits near 1 - alpha for every
    # estimator (4 tiny trajectories per job: a loose band).
    split = coverage[coverage["method"] == "split"]
    assert split.groupby("estimator")["coverage"].mean().between(0.75, 1.0).all()


def test_jobs_are_complete(study: Study) -> None:
    for job in (p for p in study.sweep.iterdir() if p.is_dir()):
        for name in ("horizons.csv", "horizon_episodes.csv", "metadata.json", "status.json"):
            assert (job / name).exists(), (job.name, name)
        assert '"complete"' in (job / "status.json").read_text()


def test_oracle_is_best_at_one_step(study: Study) -> None:
    h1 = {
        name: float(t.loc[t["horizon"] == 1, "cell_accuracy"].iloc[0])
        for name, t in study.tables.items()
    }
    assert all(h1["oracle"] >= v for v in h1.values()), h1
    assert h1["stationary"] == 0.0  # x-agents always move


def test_report_trust_horizons(study: Study) -> None:
    trust = pd.read_csv(study.report / "trust_horizons.csv")
    assert {"estimator", "threshold", "trust_horizon"} <= set(trust.columns)
    assert sorted(set(trust["estimator"])) == sorted(ESTIMATORS)
    for _, group in trust.groupby("estimator"):
        assert group["threshold"].tolist() == [0.1, 0.2, 0.3, 0.5]
        hs = group["trust_horizon"].tolist()
        assert hs == sorted(hs)  # a looser threshold never trusts less
        assert all(0 <= h <= 10 for h in hs)
    # h* agrees with each job's own risk column under the prefix rule
    for name, table in study.tables.items():
        for threshold in (0.1, 0.2, 0.3, 0.5):
            want = 0
            for r in table.sort_values("horizon")["risk"]:
                if not r <= threshold:
                    break
                want += 1
            got = trust[(trust["estimator"] == name) & (trust["threshold"] == threshold)]
            assert got["trust_horizon"].tolist() == [want], (name, threshold)


def test_report_figures_and_summary(study: Study) -> None:
    for fig in ("fig_accuracy.png", "fig_risk.png"):
        data = (study.report / fig).read_bytes()
        assert data[:8] == PNG and len(data) > 1000, fig
    text = (study.report / "summary.md").read_text()
    assert "R(h) = sum_i P(E_i) * S(E_i)" in text
    assert "Trust horizon" in text
    for name in ESTIMATORS:
        assert name in text


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["task=horizon", "estimator=none"], "estimator=none"),
        (["task=bogus"], "'task'"),
        (
            [
                "task=horizon",
                "estimator=last_action",
                "estimator.update_every=2",
                "horizon_study.anchor_every=4",
            ],
            "'horizon_study.anchor_every' (4) and 'estimator.update_every' (2) share a factor",
        ),
    ],
)
def test_bad_task_refused(tmp_path: Path, args: list[str], needle: str) -> None:
    done = _run("sabench.run", *args, cwd=tmp_path)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith("sabench: error: ") and needle in lines[0]
    assert not (tmp_path / "outputs").exists()


def test_navigation_with_a_live_estimator(tmp_path: Path) -> None:
    out = tmp_path / "nav"
    done = _run(
        "sabench.run",
        "estimator=oracle",
        "size=10",
        "episodes=20",
        "radius=3",
        f"hydra.run.dir={out}",
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    episodes = pd.read_csv(out / "episodes.csv")
    assert len(episodes) == 20
    assert (episodes["steps_estimating"] > 0).any()
    branches = (
        episodes["steps_observed"] + episodes["steps_estimating"] + episodes["steps_shortest"]
    )
    assert branches.tolist() == episodes["steps"].tolist()
    # one x-agent: one check of the belief per estimating step
    assert episodes["estimate_checks"].tolist() == episodes["steps_estimating"].tolist()
    inloop = pd.read_csv(out / "inloop.csv")
    assert {"estimator", "since_seen", "checks", "hits", "cell_accuracy"} <= set(inloop.columns)
    assert (inloop["estimator"] == "oracle").all()
    assert inloop["checks"].sum() == episodes["steps_estimating"].sum()
    assert inloop["hits"].sum() == episodes["estimate_hits"].sum()
    assert inloop["since_seen"].between(1, 7).all()  # within the default trust horizon


def test_stale_rollouts_are_scored_at_their_own_horizon() -> None:
    """update_every > 1: a held rollout must be read at h + lag, not at h."""
    from sabench.config import HorizonSettings
    from sabench.estimators import OracleConfig
    from sabench.runner.horizon import evaluate

    settings = HorizonSettings(episodes=6, length=40, anchor_every=1, min_history=1)
    acc = {}
    for every in (1, 3):
        est = OracleConfig(update_every=every).build()
        samples, _ = evaluate(est, 10, 0.1, 0.0, "epsilon_shortest", 3, 0, settings)
        acc[every] = samples.groupby("horizon")["cell_hit"].mean()
        assert samples["horizon"].max() == 10
    # epsilon 0: the oracle is exact whatever the age of its rollout (until a goal is redrawn).
    assert acc[1][1] > 0.9 and acc[3][1] > 0.9
    assert abs(acc[1][1] - acc[3][1]) < 0.1


def _study(name: str, update_every: int, **settings: int) -> tuple[pd.DataFrame, dict[str, float]]:
    from sabench.config import HorizonSettings
    from sabench.estimators import KalmanConfig, LastActionConfig
    from sabench.runner.horizon import evaluate

    schema = {"kalman": KalmanConfig, "last_action": LastActionConfig}[name]
    est = schema(update_every=update_every).build()
    # The default anchor_every: the test is about what a plain task=horizon run shows.
    return evaluate(est, 10, 0.1, 0.1, "epsilon_shortest", 3, 0, HorizonSettings(**settings))


@pytest.mark.parametrize("name", ["last_action", "kalman"])
def test_update_every_shows_its_cost(name: str) -> None:
    """Issue: anchors in step with the refresh gave update_every=2 the table of 1."""
    episodes = 12 if name == "last_action" else 6  # kalman's rollouts are costly (~1.6 ms)
    samples, cost = {}, {}
    for every in (1, 2, 3):
        samples[every], cost[every] = _study(name, every, episodes=episodes)
    h1 = {k: float(v.loc[v["horizon"] == 1, "cell_hit"].mean()) for k, v in samples.items()}
    # A rollout 1..n-1 steps old is scored at its own horizon h + lag: worse at h = 1.
    assert h1[2] < h1[1] - 0.05, h1
    assert h1[3] < h1[2], h1
    # Requested at every step, computed every n-th: about 1/n of the rollouts (ceil per episode).
    requests = cost[1]["rollout_requests"]
    assert cost[1]["rollouts"] == requests == cost[1]["anchors"]
    for every in (2, 3):
        assert cost[every]["rollout_requests"] == requests == cost[every]["anchors"]
        assert requests / every <= cost[every]["rollouts"] <= requests / every + episodes
    # The same anchors for every n: horizon 1 has one sample per anchor whatever the lag.
    assert (samples[1]["horizon"] == 1).sum() == (samples[2]["horizon"] == 1).sum() == requests
    if name == "kalman":  # thread CPU; the held rollout is near free next to a computed one
        assert cost[2]["rollout_step_us"] < 0.8 * cost[1]["rollout_step_us"], cost
        assert cost[2]["rollout_us"] > 0.7 * cost[1]["rollout_us"], cost  # per computed one


def test_anchors_do_not_change_what_is_computed() -> None:
    """Rollouts are requested every step; anchor_every only thins what is scored."""
    _, cost1 = _study("last_action", 2, episodes=12, anchor_every=1)
    stale, cost3 = _study("last_action", 2, episodes=12, anchor_every=3)
    fresh, _ = _study("last_action", 1, episodes=12, anchor_every=3)
    assert cost1["rollouts"] == cost3["rollouts"]
    assert cost1["rollout_requests"] == cost3["rollout_requests"]
    assert 3 * cost3["anchors"] == pytest.approx(cost1["anchors"], abs=3 * 12)
    # anchor_every 3 is coprime with update_every 2: its anchors meet stale rollouts too.
    h1 = {k: v.loc[v["horizon"] == 1, "cell_hit"].mean() for k, v in (("1", fresh), ("2", stale))}
    assert h1["2"] < h1["1"] - 0.05, h1


def test_anchors_in_step_with_the_refresh_are_refused() -> None:
    with pytest.raises(ValueError, match="share a factor"):
        _study("last_action", 2, episodes=1, anchor_every=2)
    with pytest.raises(ValueError, match="share a factor"):
        _study("last_action", 3, episodes=1, anchor_every=6)
