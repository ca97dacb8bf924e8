"""The report's many-o-agents section: collisions and time against m, per perception setting."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from sabench.report import team
from sabench.report.collect import find_jobs, load_episodes

PNG = b"\x89PNG\r\n\x1a\n"
MS = (1, 2, 4)
PERCEPTIONS = ("independent", "shared")


def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


@pytest.fixture(scope="module")
def sweep(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """One sweep over m and perception, and its report: (sweep folder, report folder)."""
    tmp = tmp_path_factory.mktemp("team")
    sweep, rep = tmp / "sweep", tmp / "rep"
    done = _run(
        "sabench.run",
        "-m",
        f"env.n_oagents={','.join(str(m) for m in MS)}",
        f"perception={','.join(PERCEPTIONS)}",
        "env.n_xagents=4",
        "size=10",
        "episodes=6",
        "controller=dijkstra",
        "estimator=none",
        "progress=false",
        f"hydra.sweep.dir={sweep}",
        cwd=tmp,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    done = _run("sabench.report", str(sweep), "--out", str(rep), "--boot", "200", cwd=tmp)
    assert done.returncode == 0, done.stderr[-3000:]
    return sweep, rep


def test_the_report_gets_the_team_section_its_table_and_figures(sweep: tuple[Path, Path]) -> None:
    source, rep = sweep
    text = (rep / "README.md").read_text()
    assert "## Many o-agents: collisions and time against m" in text
    assert "counts once for each of the two" in text
    assert "![collisions against m](team_collisions.png)" in text
    assert "![makespan and sum of costs against m](team_time.png)" in text
    for name in ("team_collisions.png", "team_time.png"):
        assert (rep / name).read_bytes().startswith(PNG)
    table = pd.read_csv(rep / "team.csv")
    assert sorted(zip(table["perception"], table["n_oagents"], strict=True)) == sorted(
        (p, m) for p in PERCEPTIONS for m in MS
    )
    assert (table["episodes"] == 6).all()
    # The known answer: each group's means are its episodes' means.
    episodes = load_episodes(find_jobs(source))
    means = episodes.groupby(["perception", "n_oagents"])[
        ["csr", "isr", "makespan", "sum_of_costs", "collisions", "collisions_oagent"]
    ].mean()
    for _, row in table.iterrows():
        want = means.loc[(row["perception"], row["n_oagents"])]
        for metric in want.index:
            assert row[f"{metric}_mean"] == pytest.approx(float(want[metric]), rel=1e-5)
            assert row[f"{metric}_lo"] <= row[f"{metric}_mean"] <= row[f"{metric}_hi"]
        assert row["cost_per_oagent_mean"] == pytest.approx(
            row["sum_of_costs_mean"] / row["n_oagents"], rel=1e-5
        )
    one = table[table["n_oagents"] == 1]
    assert (one["collisions_oagent_mean"] == 0).all()
    assert (one["sum_of_costs_mean"] == one["makespan_mean"]).all()
    assert (table.loc[table["perception"] == "independent", "comm_cells_sent_mean"] == 0).all()
    assert table.loc[table["perception"] == "shared", "perception_range"].notna().all()


def test_the_summary_keeps_each_m_and_perception_apart(sweep: tuple[Path, Path]) -> None:
    _, rep = sweep
    summary = pd.read_csv(rep / "summary.csv")
    assert len(summary) == len(MS) * len(PERCEPTIONS)
    assert summary[["env.n_oagents", "perception.name"]].drop_duplicates().shape[0] == len(summary)
    assert (summary["episodes"] == 6).all()
    text = (rep / "README.md").read_text()
    assert "## Against env.n_oagents (1, 2, 4)" in text


def test_is_team_and_the_columns_of_older_results(sweep: tuple[Path, Path]) -> None:
    source, _ = sweep
    episodes = load_episodes(find_jobs(source))
    assert team.is_team(episodes)
    assert team.is_team(episodes[episodes["n_oagents"] == 4])
    assert not team.is_team(episodes[episodes["n_oagents"] == 1])
    assert not team.is_team(pd.DataFrame())
    # Results written before the team columns existed: one o-agent, independent perception.
    cols = [*team.PERCEPTION, "n_oagents", "track_oagents", "csr", "isr", "makespan"]
    cols += ["sum_of_costs", "collisions_oagent", "comm_cells_sent", "comm_cells_new"]
    single = episodes[(episodes["n_oagents"] == 1) & (episodes["perception"] == "independent")]
    old = single.drop(
        columns=[*cols, "env.n_oagents", *(c for c in episodes if c.startswith("perception."))]
    )
    assert not team.is_team(old)
    table = team.team_table(old, n_boot=50)
    assert len(table) == 1
    row = table.iloc[0]
    assert row["n_oagents"] == 1 and row["perception"] == "independent"
    assert row["csr_mean"] == pytest.approx(old["success"].astype(float).mean())
    assert row["makespan_mean"] == pytest.approx(old["steps"].mean())
    assert row["collisions_oagent_mean"] == 0
