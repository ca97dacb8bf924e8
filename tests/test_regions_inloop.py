"""Regions that hold where they are used: anchors drawn as the loop draws them, Mondrian
thresholds per (horizon, track-length bin), and the in-loop coverage of every region handed over
(``coverage_inloop.csv``)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sabench.config import HorizonSettings
from sabench.conformal.calibration import (
    CALIBRATION_VERSION,
    Calibration,
    calibrate,
    calibration_key,
    calibration_spec,
    run_gaps,
)
from sabench.conformal.inloop import COLUMNS, InloopCoverage
from sabench.conformal.intervals import Draws, Stream, replay
from sabench.conformal.mondrian import LENGTH_BINS, GroupedScores, length_bin
from sabench.conformal.regions import Issued, RegionBeliefs
from sabench.conformal.settings import ConformalConfig
from sabench.conformal.study import COLUMNS as STUDY_COLUMNS
from sabench.conformal.study import CoverageScorer
from sabench.controllers import GameConfig
from sabench.envs.maps import GridMap
from sabench.estimators import KalmanConfig, StationaryConfig
from sabench.estimators.base import Estimator, Rollout
from sabench.monitor import EpisodeMonitor
from sabench.runner import run_job
from sabench.runner.episode import run_episode
from sabench.runner.job import episode_parts
from sabench.runner.status import JOB_FILES
from sabench.sensing import PeriodicSensingConfig
from tests.helpers import tiny_config

#: A seed of their own: test_trust.py tampers with the sidecar of the seed-0 calibration in the
#: session's model folder.
SMALL = ConformalConfig(calibration_episodes=300, seed=5)
OPEN = GridMap(np.zeros((7, 7), dtype=bool))


def _spec(episodes: int = 30, gaps: dict | None = None, name: str = "stationary") -> dict:
    spec = {
        "version": CALIBRATION_VERSION,
        "estimator": {"name": name, "horizon": 3},
        "model": None,
        "world": {
            "size": 8,
            "obstacle_density": 0.1,
            "epsilon": 0.1,
            "xagent_policy": "epsilon_shortest",
        },
        "episodes": episodes,
        "seed": 0,
        "length": 32,
    }
    if gaps is not None:
        spec["gaps"] = gaps
    return spec


def _sightings(monkeypatch: pytest.MonkeyPatch) -> list[list[int]]:
    """Record the steps every episode of every estimator observes, one list per reset."""
    seen: list[list[int]] = []
    observe, reset = Estimator.observe, Estimator.reset

    def observing(self: Estimator, t: int, visible: dict) -> None:
        if visible:
            seen[-1].append(t)
        observe(self, t, visible)

    def resetting(self: Estimator, *args: object) -> None:
        seen.append([])
        reset(self, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(Estimator, "observe", observing)
    monkeypatch.setattr(Estimator, "reset", resetting)
    return seen


# ------------------------------------------------------------------------------ anchors


def test_anchors_start_at_the_first_sighting_one_per_track_length_bin(monkeypatch) -> None:
    """Each calibration trajectory gives one anchor per length bin, the bin-1 anchor at the
    track's first sighting; tracks start at a step of the x-agent's walk (0..L-1), not at its
    spawn, and the length kept is the estimator's own count."""
    seen = _sightings(monkeypatch)
    lengths: list[tuple[int, int]] = []  # (request step, the estimator's track length)
    rollout = Estimator.rollout

    def asking(self: Estimator, index: int, t: int) -> Rollout | None:
        lengths.append((t, self.tracks[index].length))
        return rollout(self, index, t)

    monkeypatch.setattr(Estimator, "rollout", asking)
    cal = calibrate(StationaryConfig(horizon=3).build(), _spec(), progress=False)
    assert cal.group is not None and cal.length is not None and cal.trajectory is not None
    # update_every = 1: a rollout is asked for at the anchors only, bins in order.
    assert [n for _, n in lengths] == cal.length.tolist()
    assert [length_bin(int(n)) for n in cal.length] == cal.group.tolist()
    for i in range(30):
        mine = cal.trajectory == i
        assert cal.group[mine].tolist() == list(range(len(LENGTH_BINS)))  # every bin, in order
    assert (cal.length[cal.group == 0] == 1).all()  # a first sighting
    firsts = [steps[0] for steps in seen]
    assert len(firsts) == 30 and min(firsts) >= 0 and max(firsts) < 8
    assert len(set(firsts)) > 3  # entries are drawn, not always the spawn
    for steps in seen:  # every step seen from the entry on (no gaps in this spec)
        assert steps == list(range(steps[0], steps[0] + len(steps)))
    assert cal.scores.shape == cal.scores0.shape == (30 * len(LENGTH_BINS), 3)
    assert (cal.scores0 <= cal.scores).all()  # u = 0: the conservative end


def test_calibration_sees_trajectories_through_the_run_gap_model(monkeypatch) -> None:
    """``gaps`` of the spec (the run's sensing: periodic k, env.detect_prob) decide which steps
    the estimator sees; the track runs on across the gaps, and the key tells the models apart."""
    seen = _sightings(monkeypatch)
    spec = _spec(gaps={"scan_every": 2, "detect_prob": 1.0})
    cal = calibrate(StationaryConfig(horizon=3).build(), spec, progress=False)
    for steps in seen:
        assert len(steps) > 1 and set(np.diff(steps).tolist()) == {2}
    assert cal.length.max() >= 8  # one track across the gaps
    plain = calibration_spec(StationaryConfig(), SMALL, 8, 32)
    gapped = calibration_spec(StationaryConfig(), SMALL, 8, 32, gaps=(2, 0.8))
    assert plain["gaps"] == {"scan_every": 1, "detect_prob": 1.0}
    assert calibration_key(plain) != calibration_key(gapped)
    # Where the gap model comes from: the run's sensing, or the horizon study's keys.
    cfg = tiny_config(estimator=StationaryConfig(), env={"detect_prob": 0.8})
    assert run_gaps(cfg) == (1, 0.8)
    assert run_gaps(replace(cfg, sensing=PeriodicSensingConfig(k=3))) == (3, 0.8)
    study = replace(cfg, task="horizon", horizon_study=HorizonSettings(scan_every=2))
    assert run_gaps(study) == (2, 1.0)


# ------------------------------------------------------------------------------ thresholds


def _grouped(horizon: int = 2) -> Calibration:
    """Bin 0 ("1"): scores 0.1..0.9 (n = 9); bin 1 ("2"): 0.55..0.95 (n = 5); bins 2-4 empty.
    Randomized scores are these plus 0.01 (the loop reads ``scores0``)."""
    base = np.r_[np.arange(1, 10) / 10.0, np.arange(55, 100, 10) / 100.0]
    s0 = np.tile(base[:, None], (1, horizon))
    group = np.r_[np.zeros(9, int), np.ones(5, int)]
    spec = {"version": CALIBRATION_VERSION, "estimator": {"name": "x", "horizon": horizon}}
    n = s0.shape[0]
    return Calibration(
        calibration_key(spec),
        spec,
        s0 + 0.01,
        np.zeros((n, horizon), dtype=np.int64),
        np.zeros((n, horizon)),
        np.ones(horizon),
        scores0=s0,
        group=group,
        trajectory=np.r_[np.arange(9), np.arange(5)],
        length=np.r_[np.ones(9, int), np.full(5, 2)],
        free_cells=np.full(n, 49),
    )


def test_thresholds_per_bin_and_the_pooled_fallback() -> None:
    """Mondrian split conformal: each bin's threshold is the ``ceil((n_b + 1)(1 - alpha))``-th
    of its own scores; a bin too small for that (``k > n_b``) takes the pooled threshold."""
    table = GroupedScores(_grouped().scores0, _grouped().group)
    assert table.counts[:, 0].tolist() == [9, 5, 0, 0, 0, 14]
    q = table.thresholds(0.2)
    assert q[0, 0] == pytest.approx(0.8)  # ceil(10 * 0.8) = 8th of 9
    assert q[1, 0] == pytest.approx(0.95)  # ceil(6 * 0.8) = 5th of 5
    pooled = np.sort(table.column(5, 1))[int(np.ceil(15 * 0.8)) - 1]
    assert q[2, 0] == q[5, 0] == pytest.approx(pooled)  # empty bins: pooled
    q = table.thresholds(0.1)
    assert q[0, 0] == pytest.approx(0.9)  # ceil(10 * 0.9) = 9th of 9
    assert q[1, 0] == q[5, 0] == pytest.approx(0.95)  # ceil(6 * 0.9) = 6 > 5: pooled, 14th
    assert table.own(0.1)[:, 0].tolist() == [True, False, False, False, False, True]
    assert [table.row_of(n) for n in (1, 2, 3, 4, 7, 8, 50, None)] == [0, 1, 2, 3, 3, 4, 4, 5]


def test_loop_regions_read_the_bin_of_the_track_and_adapt_per_bin() -> None:
    """The loop's threshold is its (horizon, length bin)'s, on the u = 0 scores; under
    ``adaptive`` a miss in one bin moves that bin's level only."""
    beliefs = RegionBeliefs(_grouped(), 0.2, "split")
    beliefs.reset(OPEN)
    assert beliefs.threshold(1, length=1) == pytest.approx(0.8)  # scores0, not scores
    assert beliefs.threshold(1, length=2) == pytest.approx(0.95)
    # Mass above the three cells: 0, 0.5, 0.82. Bin "1" (q = 0.8) keeps two; bin "8+" is
    # empty and reads the pooled q = 0.85 (12th of 14), which keeps all three.
    dist = {(3, 3): 0.5, (3, 4): 0.32, (3, 2): 0.18}
    assert set(beliefs.region(0, dist, 1, (3, 3), 1, length=1)) == {(3, 3), (3, 4)}
    assert beliefs.threshold(1, length=9) == pytest.approx(0.85)
    assert set(beliefs.region(0, dist, 1, (3, 3), 1, length=9)) == {(3, 3), (3, 4), (3, 2)}
    adaptive = RegionBeliefs(_grouped(), 0.2, "adaptive", 0.05)
    adaptive.reset(OPEN)
    adaptive.region(0, dist, 1, (3, 3), 1, length=2)
    adaptive.seen(0, 1, (0, 0))  # outside: a miss of bin "2" at horizon 1
    levels = adaptive.levels()
    assert levels.shape == (6, 2)
    assert levels[1, 0] == pytest.approx(0.2 - 0.05 * 0.8)
    assert np.delete(levels.ravel(), 2) == pytest.approx(0.2)


def test_every_region_handed_over_is_logged_with_its_age() -> None:
    beliefs = RegionBeliefs(_grouped(horizon=3), 0.2)
    beliefs.reset(OPEN)
    dist = {(3, 3): 1.0}
    beliefs.region(0, dist, 3, (3, 3), 5, length=2, now=4)  # hidden 2 steps: next cell
    beliefs.region(0, dist, 2, (3, 3), 4, length=2, now=4)  # ... and where it is now
    beliefs.region(1, dist, 1, (3, 3), 5, length=1, now=4)  # in sight: next cell
    issued = beliefs.issued_by(4)
    assert [(r.index, r.target_t, r.age, r.h, r.row, r.behind) for r in issued] == [
        (0, 5, 2, 3, 1, 5),
        (0, 4, 2, 2, 1, 5),
        (1, 5, 0, 1, 0, 9),
    ]
    assert beliefs.issued_by(5) == []  # a step that handed nothing over
    beliefs.region(1, dist, 1, (3, 3), 6, length=1, now=5)
    assert len(beliefs.issued_by(5)) == 1 and beliefs.issued_by(4) == []


def test_the_flow_counts_a_regions_horizon_from_the_last_sighting(monkeypatch) -> None:
    """Under update_every = 2 the rollout held can be a step older than the last sighting: the
    calibration's horizon (steps after the sighting, the rollout's own being h + lag) and the
    track's length pick the threshold, not the rollout's horizon."""
    calls: list[tuple[int, int, int, int, int]] = []
    region = RegionBeliefs.region

    def spying(self, index, dist, h, origin, target_t, length=None, now=None):  # type: ignore[no-untyped-def]
        est = parts.agent.estimator
        track, held = est.tracks[index], est.rollout(index, now)
        calls.append((h, target_t - track.t, target_t - held.origin_t, length, track.length))
        return region(self, index, dist, h, origin, target_t, length, now)

    monkeypatch.setattr(RegionBeliefs, "region", spying)
    cfg = tiny_config(
        estimator=KalmanConfig(update_every=2),
        controller=GameConfig(belief="region"),
        conformal=SMALL,
        env={"n_xagents": 3},
    )
    parts = episode_parts(cfg)
    for episode in range(6):
        run_episode(parts.env, parts.agent, cfg.seed, episode, parts.labels, EpisodeMonitor())
    assert calls and all(h == since and n == length for h, since, _, n, length in calls)
    assert any(rolled > h for h, _, rolled, _, _ in calls)  # some rollouts were held: a lag


# ------------------------------------------------------------------------------ in-loop tally


def test_inloop_coverage_counts_checks_and_widens_for_the_calibration_draw() -> None:
    cov = InloopCoverage("gru", "split", 0.1)
    inside, outside = frozenset({(1, 1)}), frozenset({(2, 2)})
    x_now, x_next = [(1, 1), (1, 1), None], [(1, 1), (1, 1), None]
    for episode in range(40):
        issued = [
            Issued(0, 4, 0, 1, 0, 50, inside),  # next, covered
            Issued(1, 4, 0, 1, 0, 50, inside if episode % 4 else outside),  # next, 3/4 missed
            Issued(1, 3, 2, 2, 0, 50, inside),  # now, covered
            Issued(2, 4, 0, 1, 0, 50, inside),  # an agent gone from the grid: not checked
            Issued(0, 5, 1, 3, 0, 50, inside),  # two steps ahead: not checkable now
        ]
        cov.add(episode, issued, 3, x_now, x_next)
    table = cov.table(seed=0)
    assert list(table.columns) == list(COLUMNS)
    rows = table.set_index(["age", "target"])
    assert rows.loc[(0, "next"), "n"] == 80 and rows.loc[(2, "now"), "n"] == 40
    assert rows.loc[(0, "next"), "coverage"] == pytest.approx(0.875)  # 40 + 30 of 80
    assert rows.loc[(2, "now"), "coverage"] == 1.0
    assert table.index.size == 2  # the unchecked ones made no row
    r = rows.loc[(0, "next")]
    assert r.coverage_lo < r.coverage < r.coverage_hi
    # Fewer calibration scores behind the thresholds: a wider interval.
    many = InloopCoverage("gru", "split", 0.1)
    for (episode, age, target, (h, row, _)), (n, c) in cov.counts.items():
        many.counts[(episode, age, target, (h, row, 10**6))] = [n, c]
    wide = r.coverage_hi - r.coverage_lo
    m = many.table(seed=0).set_index(["age", "target"]).loc[(0, "next")]
    assert m.coverage == r.coverage and wide > (m.coverage_hi - m.coverage_lo) + 0.02


def test_the_runner_checks_every_region_against_the_true_cells() -> None:
    """Each next-cell region against the x-agent's cell after the move, each region of a hidden
    x-agent's cell now against its cell at the decision: recounted here from the step hook."""
    cfg = tiny_config(
        estimator=KalmanConfig(),
        controller=GameConfig(belief="region"),
        conformal=SMALL,
        env={"n_xagents": 3},
    )
    parts = episode_parts(cfg)
    cov = InloopCoverage("kalman", "split", 0.1)
    want: dict[tuple[int, str], list[int]] = {}

    def check(view) -> None:
        for b in view.beliefs:
            for target, region, truth in (
                ("next", b.next_cells, view.x_after[b.index]),
                ("now", b.cells if b.cell is None else {}, view.x_before[b.index]),
            ):
                if region:
                    slot = want.setdefault((b.steps_since_seen, target), [0, 0])
                    slot[0] += 1
                    slot[1] += truth in region

    for episode in range(12):
        run_episode(
            parts.env,
            parts.agent,
            cfg.seed,
            episode,
            parts.labels,
            EpisodeMonitor(),
            sensing=parts.sensing,
            on_step=check,
            coverage=cov,
        )
    table = cov.table(seed=0)
    got = {(int(r.age), r.target): [int(r.n), round(r.coverage * r.n)] for r in table.itertuples()}
    assert got == want and sum(n for n, _ in want.values()) > 20


def test_every_o_agent_of_a_team_checks_its_regions() -> None:
    from sabench.runner.danger import DangerTally
    from sabench.runner.team import run_team_episode
    from sabench.runner.team_job import team_agents

    cfg = tiny_config(
        estimator=StationaryConfig(),
        controller=GameConfig(belief="region"),
        conformal=SMALL,
        env={"n_oagents": 2, "n_xagents": 2},
    )
    parts = episode_parts(cfg)
    agents, _ = team_agents(cfg, parts)
    env = cfg.env.build_team(cfg.size, parts.labels.radius)
    cov, danger = InloopCoverage("stationary", "split", 0.1), DangerTally(0.1)
    for episode in range(8):
        args = (env, agents, cfg.seed, episode, parts.labels, EpisodeMonitor(), cfg.perception)
        run_team_episode(*args, None, None, None, danger, coverage=cov)
    table = cov.table(seed=0)
    nxt = table[table["target"] == "next"].set_index("age")["n"]
    beliefs = danger.table(parts.labels).groupby("age")["beliefs"].sum()
    assert nxt.sum() > 0 and nxt.to_dict() == beliefs[beliefs > 0].to_dict()


def test_region_jobs_write_coverage_inloop(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    cfg = tiny_config(
        estimator=StationaryConfig(), controller=GameConfig(belief="region"), conformal=SMALL
    )
    run_job(cfg, tmp_path / "region")
    table = pd.read_csv(tmp_path / "region" / "coverage_inloop.csv")
    assert list(table.columns) == list(COLUMNS) and len(table) > 0
    assert (table["estimator"] == "stationary").all() and (table["method"] == "split").all()
    # One next-cell region per belief handed over: the danger tally's beliefs, age by age.
    danger = pd.read_csv(tmp_path / "region" / "danger.csv").groupby("age")["beliefs"].sum()
    nxt = table[table["target"] == "next"].set_index("age")["n"]
    assert nxt.to_dict() == danger[danger > 0].to_dict()
    status = json.loads((tmp_path / "region" / "status.json").read_text())
    assert "coverage_inloop.csv" in status["files"] and "coverage_inloop.csv" in JOB_FILES
    meta = json.loads((tmp_path / "region" / "metadata.json").read_text())["regions"]
    assert meta["rows"] == ["1", "2", "3", "4-7", "8+", "pooled"]
    assert meta["gaps"] == {"scan_every": 1, "detect_prob": 1.0}
    # Without regions, no file.
    run_job(replace(cfg, controller=GameConfig()), tmp_path / "plain")
    assert not (tmp_path / "plain" / "coverage_inloop.csv").exists()


def test_the_report_shows_inloop_coverage_beside_the_offline_one(tmp_path: Path, monkeypatch):
    from sabench.report.collect import find_jobs
    from sabench.report.coverage import inloop_coverage_section

    monkeypatch.chdir(tmp_path)
    est = StationaryConfig()
    nav = tiny_config(estimator=est, controller=GameConfig(belief="region"), conformal=SMALL)
    run_job(nav, tmp_path / "src" / "nav")
    study = replace(nav, task="horizon", horizon_study=HorizonSettings(episodes=2))
    run_job(study, tmp_path / "src" / "study")
    text = inloop_coverage_section(find_jobs(tmp_path / "src"), tmp_path / "report")
    assert "Calibrated regions in the loop" in text
    offline = pd.read_csv(tmp_path / "src" / "study" / "horizons.csv")
    h1 = offline[(offline["method"] == "split") & (offline["horizon"] == 1)].iloc[0]
    cell = f"{h1.coverage:.3f} [{h1.coverage_lo:.3f}, {h1.coverage_hi:.3f}]"
    age0 = next(line for line in text.splitlines() if line.startswith("| stationary | split |"))
    assert age0.split(" | ")[3] == "0" and age0.rstrip(" |").endswith(cell)
    written = pd.read_csv(tmp_path / "report" / "coverage_inloop.csv")
    assert set(COLUMNS) <= set(written.columns)


# ------------------------------------------------------------------------------ the study


def _study_scores(rng: np.random.Generator) -> Calibration:
    """Uniform scores per bin; bin "8+" holds only 20 (too few for the joint alpha / H)."""
    counts = [300, 300, 300, 300, 20]
    group = np.concatenate([np.full(n, b) for b, n in enumerate(counts)])
    scores = rng.random((group.size, 3))
    traj = np.concatenate([np.arange(n) for n in counts])
    spec = {"version": CALIBRATION_VERSION, "estimator": {"name": "x", "horizon": 3}}
    n = group.size
    zeros = np.zeros((n, 3))
    return Calibration(
        calibration_key(spec),
        spec,
        scores,
        zeros.astype(int),
        zeros,
        np.ones(3),
        group=group,
        trajectory=traj,
    )


def test_the_study_scores_each_anchor_in_its_bin_and_the_bootstrap_replays_it() -> None:
    """The scorer reads the anchor's bin (told, or counted from the study's min_history); the
    bootstrap's thresholds, replayed with the calibration itself, are the scorer's to the bit,
    a bin that falls back to the pooled scores included."""
    rng = np.random.default_rng(0)
    cal = _study_scores(rng)
    scorer = CoverageScorer(cal, 0.1, 0.05, seed=0, min_history=4, anchor_every=2)
    assert not scorer.table.own(0.1 / 3)[4].any()  # "8+" falls back at the joint level
    cells = [(3 + dr, 3 + dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1)]
    rows = []
    for episode in range(20):
        for k, t in enumerate(range(3, 9)):
            scorer.reveal(t)
            dists = [dict(zip(cells, rng.dirichlet(np.ones(9)).tolist(), strict=True))] * 3
            rollout = Rollout((3, 3), t, np.full((3, 4), 0.25), dists)
            for h in range(1, 4):
                true = cells[rng.integers(9)]
                length = None if episode % 2 else [1, 2, 3, 5, 8, 20][k]
                rows.append((episode, t, h, *scorer.score(OPEN, rollout, t, h, 0, true, length)))
        scorer.reveal(None)
    samples = pd.DataFrame(rows, columns=["episode", "anchor", "horizon", *STUDY_COLUMNS])
    counted = samples[samples["episode"] % 2 == 1].groupby("anchor")["length_bin"].first()
    assert counted.tolist() == [3, 3, 4, 4, 4, 4]  # lengths 4, 6, 8, ... (min_history 4, every 2)
    told = samples[samples["episode"] % 2 == 0].groupby("anchor")["length_bin"].first()
    assert told.tolist() == [0, 1, 2, 3, 4, 4]
    stream = Stream.of(samples, 3)
    draws = Draws.of(cal.scores, cal.group, cal.trajectory, set(range(5)), True, 1, None)
    table = scorer.table
    for target, gamma, column in (
        (0.1, 0.0, "covered_split"),
        (0.1, 0.05, "covered_adaptive"),
        (0.1 / 3, 0.0, "covered_joint_split"),
        (0.1 / 3, 0.05, "covered_joint_adaptive"),
    ):
        flags = replay(stream, draws, table.own(target), target, gamma)[0]
        assert flags.tolist() == samples[column].astype(bool).tolist(), column
