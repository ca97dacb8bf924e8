"""One job: build the pieces from a validated config, run its episodes, write its folder.

A job folder holds, once complete:

- ``episodes.csv`` (``episodes.csv.xz`` with ``compress=true``): one row per episode (columns in
  the README);
- ``metadata.json``: resolved config, overrides, git commit and dirty flag, package versions,
  torch threads, machine, and the job's own psutil figures;
- ``status.json``: ``{"status": "complete", "files": {name: sha256}}``, written last. While the
  job runs it says ``running``; a job that raised says ``failed`` with the traceback, one stopped
  by Ctrl-C ``interrupted`` (:mod:`sabench.jobfolder`, :mod:`sabench.runner.status`).

Every file is written atomically, so a killed job never leaves a file that looks complete. A
folder that already holds a complete job of the same config is kept as it is (a resumed sweep
skips it); one of another config is refused; an unfinished or failed one is cleared and re-run.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import io
import lzma
import sys
import time
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm import tqdm

from sabench.config import (
    RunConfig,
    controller_config,
    estimator_config,
    flow_settings,
    resolve_trust_horizon,
    run_radius,
)
from sabench.conformal.study import CoverageScorer
from sabench.controllers import SituationalAgent
from sabench.io import atomic_write_bytes, atomic_write_json, atomic_write_text, sha256
from sabench.jobfolder import check_folder, owner
from sabench.monitor import EpisodeMonitor, ProcessMonitor
from sabench.provenance import git_info, machine_info, package_versions
from sabench.runner.calibrated import coverage_tally, region_beliefs, regions_record, sensing_policy
from sabench.runner.danger import DangerTally
from sabench.runner.episode import TIMING_COLUMNS, EpisodeLabels, run_episode
from sabench.runner.horizon import evaluate, horizon_table, per_episode
from sabench.runner.parts import INTERRUPT, WARMUP_EPISODE, EpisodeParts
from sabench.runner.status import clear_job, mark_failed

#: Version of the result files' layout per task; the report refuses to mix versions.
RESULT_SCHEMA = "sabench.navigate/1"
HORIZON_SCHEMA = "sabench.horizon/1"
#: Files of a complete job per task, checksummed in status.json.
RESULT_FILES: tuple[str, ...] = ("episodes.csv", "metadata.json")
HORIZON_FILES: tuple[str, ...] = (
    "horizons.csv",
    "horizon_episodes.csv",
    "coverage_joint.csv",
    "metadata.json",
)


def _now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds")


def prepare_job_dir(out_dir: Path, config: dict[str, Any]) -> bool:
    """Make ``out_dir`` ready for a job of ``config``; True if it already holds that job, complete.

    A complete job of the same config (every key but ``progress`` and ``compress``) is kept and
    the caller skips it. An unfinished, failed, interrupted or corrupt one is cleared for a re-run.

    Raises:
        ResultsError: from :func:`sabench.jobfolder.check_folder`.
    """
    state = check_folder(out_dir, config)
    if state.state == "complete":
        return True
    if state.state != "empty":
        clear_job(out_dir)
    return False


def _existing_table(out_dir: Path) -> pd.DataFrame:
    for name in ("episodes.csv", "episodes.csv.xz", "horizons.csv"):
        if (out_dir / name).exists():
            return pd.read_csv(out_dir / name)
    return pd.DataFrame()


def config_record(cfg: RunConfig, resolved: dict[str, Any] | None) -> dict[str, Any]:
    """The config a job records: Hydra's resolved config, or the dataclass itself."""
    if resolved:
        return resolved
    return dataclasses.asdict(cfg)


def set_torch_threads(n: int) -> int:
    """Set torch's intra-op thread count and return what torch reports."""
    import torch  # lazy: importing torch costs about a second and only this needs it here

    torch.set_num_threads(n)
    return int(torch.get_num_threads())


def run_job(
    cfg: RunConfig,
    out_dir: Path,
    *,
    resolved: dict[str, Any] | None = None,
    overrides: list[str] | None = None,
) -> pd.DataFrame:
    """Run every episode of ``cfg`` and write the job folder ``out_dir``.

    Args:
        cfg: A validated run config.
        out_dir: The job folder (created; must not hold results yet).
        resolved: The resolved config as plain containers, for metadata.json.
        overrides: The command-line overrides of this job, for metadata.json.

    Returns:
        The episodes (or horizons) table that was written, or that a complete job of the same
        config had written before (then nothing runs).

    Raises:
        ResultsError: if ``out_dir`` holds a complete job of another config.
    """
    record = config_record(cfg, resolved)
    if prepare_job_dir(out_dir, record):
        return _existing_table(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    started = _now()
    try:  # the marker too: a Ctrl-C right after it must not leave a job that looks running
        atomic_write_json(
            out_dir / "status.json", {"status": "running", "started": started, **owner()}
        )
        run = _run_horizon if cfg.task == "horizon" else _run
        table = run(cfg, out_dir, record, overrides or [], started)
    except BaseException as err:
        mark_failed(out_dir, err, started)
        raise
    return table


def episode_parts(cfg: RunConfig) -> EpisodeParts:
    """Build what a navigation job's episodes run with; ``python -m sabench.watch`` replays an
    episode with the very same parts."""
    radius = run_radius(cfg)
    env = cfg.env.build(cfg.size, radius)
    controller_cfg = controller_config(cfg)
    estimator_cfg = estimator_config(cfg)
    trust, trust_source = resolve_trust_horizon(cfg)
    estimator = estimator_cfg.build()
    agent = SituationalAgent(
        controller_cfg.build(radius, flow_settings(cfg)),
        estimator,
        trust,
        region_beliefs(cfg, estimator),
    )
    perception = cfg.perception
    labels = EpisodeLabels(
        controller=controller_cfg.name,
        estimator=estimator_cfg.name,
        size=cfg.size,
        radius=radius,
        n_xagents=cfg.env.n_xagents,
        obstacle_density=cfg.env.obstacle_density,
        epsilon=cfg.env.epsilon,
        xagent_policy=cfg.env.xagent_policy,
        trust_horizon=trust,
        detect_prob=cfg.env.detect_prob,
        position_noise=cfg.env.position_noise,
        sensing_delay=cfg.env.sensing_delay,
        sensing=cfg.sensing.name,
        sensing_params=tuple(cfg.sensing.params().items()),
        n_oagents=cfg.env.n_oagents,
        perception=perception.name,
        perception_range=perception.params()["perception_range"],
        perception_budget_cells=perception.params()["perception_budget_cells"],
        perception_share=perception.params()["perception_share"],
        track_oagents=bool(getattr(estimator_cfg, "track_oagents", True)),
    )
    sensing = sensing_policy(cfg, estimator, radius)
    return EpisodeParts(env, agent, labels, sensing, trust, trust_source)


def _run(
    cfg: RunConfig,
    out_dir: Path,
    resolved: dict[str, Any],
    overrides: list[str],
    started: str,
) -> pd.DataFrame:
    threads = set_torch_threads(cfg.torch_threads)
    parts = episode_parts(cfg)
    env, agent, labels, sensing = parts.env, parts.agent, parts.labels, parts.sensing
    trust, trust_source = parts.trust, parts.trust_source
    monitor = EpisodeMonitor()
    job_monitor = ProcessMonitor()
    job_monitor.start()
    steps_log: list[dict[str, Any]] | None = [] if cfg.record_steps else None
    inloop: dict[int, list[int]] = {}
    danger = DangerTally(cfg.risk.flag_prob)
    coverage = coverage_tally(cfg, agent)
    rows = []
    name = ",".join(overrides) or out_dir.name
    bar = tqdm(
        range(cfg.episodes),
        desc=name,
        unit="ep",
        disable=not (cfg.progress and sys.stderr.isatty()),
        leave=False,
    )
    agent_rows: list[dict[str, Any]] | None = None
    if cfg.env.n_oagents > 1:
        from sabench.runner.team_job import team_episodes

        agent_rows = []
        rows = team_episodes(
            cfg, parts, bar, monitor, steps_log, inloop, danger, agent_rows, coverage
        )
    else:
        # One untimed warm-up episode on a seed no recorded episode uses, so the first recorded
        # episode does not carry the process's cold caches and lazy imports in its CPU figures.
        run_episode(env, agent, cfg.seed, WARMUP_EPISODE, labels, EpisodeMonitor(), sensing=sensing)
        for episode in bar:
            if INTERRUPT.is_set():
                raise KeyboardInterrupt
            rows.append(
                run_episode(
                    env,
                    agent,
                    cfg.seed,
                    episode,
                    labels,
                    monitor,
                    steps_log,
                    inloop,
                    danger,
                    sensing,
                    coverage=coverage,
                )
            )
    job = job_monitor.stop()
    table = pd.DataFrame(rows)
    episodes_file = write_episodes(out_dir, table, cfg.compress)
    if agent_rows is not None:
        write_episodes(out_dir, pd.DataFrame(agent_rows), cfg.compress, name="oagents")
    if steps_log is not None:
        atomic_write_text(out_dir / "steps.csv", _csv(pd.DataFrame(steps_log)))
    if agent.estimator.active:
        atomic_write_text(out_dir / "inloop.csv", _csv(_inloop_table(inloop, labels)))
    if coverage is not None:
        text = _csv(coverage.table(cfg.seed))
        atomic_write_text(out_dir / "coverage_inloop.csv", text)
    danger_text = _csv(danger.table(labels))
    if cfg.compress:  # as episodes.csv.xz: xz writes no timestamp, the bytes repeat
        atomic_write_bytes(out_dir / "danger.csv.xz", lzma.compress(danger_text.encode(), preset=9))
    else:
        atomic_write_text(out_dir / "danger.csv", danger_text)
    metadata = {
        **_provenance(RESULT_SCHEMA, resolved, overrides, threads, started),
        "models": models_used(cfg),
        "trust_horizon": {"value": trust, **trust_source},
        "belief": getattr(controller_config(cfg), "belief", "distribution"),
        "regions": regions_record(agent),
        "episodes": len(rows),
        "columns": list(table.columns),
        "job": {
            "wall_s": job.wall_s,
            "process_cpu_s": job.cpu_s,
            "cpu_percent_psutil": job.cpu_percent,
            "rss_mb_end": job.rss_mb,
            "rss_peak_mb": job.rss_peak_mb,
            "memory_percent_psutil": job.memory_percent,
            "decision_cpu_s": float(table["decision_cpu_s"].sum()),
            "steps": int(table["steps"].sum()),
            "note": "cpu_percent_psutil is psutil.Process.cpu_percent over the whole job "
            "(100 = one core); memory_percent_psutil is psutil.Process.memory_percent (RSS as % "
            "of the machine's RAM) at the job's end; rss_peak_mb is the process high-water mark "
            "(ru_maxrss), which spans every job the process ran before this one.",
        },
    }
    atomic_write_json(out_dir / "metadata.json", metadata)
    names = (
        "oagents.csv",
        "oagents.csv.xz",
        "steps.csv",
        "inloop.csv",
        "coverage_inloop.csv",
        "danger.csv",
        "danger.csv.xz",
    )
    extra = tuple(f for f in names if (out_dir / f).exists())
    _complete(out_dir, started, (episodes_file, "metadata.json", *extra))
    return table


def _provenance(
    schema: str, resolved: dict[str, Any], overrides: list[str], threads: int, started: str
) -> dict[str, Any]:
    return {
        "schema": schema,
        "config": resolved,
        "overrides": overrides,
        "git": git_info(),
        "packages": package_versions(),
        "torch_threads": threads,
        "machine": machine_info(),
        "started": started,
        "ended": _now(),
        "time_unix": time.time(),
    }


def models_used(cfg: RunConfig) -> dict[str, str | None]:
    """The saved model file behind the controller and the estimator (None: they need none)."""
    out: dict[str, str | None] = {}
    controller, estimator = controller_config(cfg), estimator_config(cfg)
    out["controller"] = (
        str(controller.model_path(cfg.radius, flow_settings(cfg)))
        if hasattr(controller, "model_path")
        else None
    )
    out["estimator"] = str(estimator.model_path()) if hasattr(estimator, "model_path") else None
    return out


def _complete(out_dir: Path, started: str, files: tuple[str, ...]) -> None:
    atomic_write_json(
        out_dir / "status.json",
        {
            "status": "complete",
            "started": started,
            "ended": _now(),
            "files": {f: sha256(out_dir / f) for f in files},
        },
    )


def _run_horizon(
    cfg: RunConfig,
    out_dir: Path,
    resolved: dict[str, Any],
    overrides: list[str],
    started: str,
) -> pd.DataFrame:
    threads = set_torch_threads(cfg.torch_threads)
    estimator_cfg = estimator_config(cfg)
    estimator = estimator_cfg.build()
    from sabench.conformal.calibration import obtain_for  # the model store imports the runner

    calibration = obtain_for(cfg, estimator)
    hs, c = cfg.horizon_study, cfg.conformal
    scorer = CoverageScorer(
        calibration, c.alpha, c.gamma, cfg.seed, hs.min_history, hs.anchor_every
    )
    job_monitor = ProcessMonitor()
    job_monitor.start()
    samples, cost = evaluate(
        estimator,
        cfg.size,
        cfg.env.obstacle_density,
        cfg.env.epsilon,
        cfg.env.xagent_policy,
        cfg.radius,
        cfg.seed,
        cfg.horizon_study,
        scorer,
    )
    per_horizon, joint = scorer.tables(samples, seed=cfg.seed)
    table = horizon_table(samples, cfg.risk.model(), seed=cfg.seed, coverage=per_horizon)
    joint.insert(0, "estimator", estimator_cfg.name)
    job = job_monitor.stop()
    labels = {
        "estimator": estimator_cfg.name,
        "size": cfg.size,
        "obstacle_density": cfg.env.obstacle_density,
        "epsilon": cfg.env.epsilon,
        "xagent_policy": cfg.env.xagent_policy,
        "update_every": estimator_cfg.update_every,
    }
    for i, (key, value) in enumerate(labels.items()):
        table.insert(i, key, value)
    table["threshold"] = cfg.risk.threshold
    table["observe_cpu_us"] = cost["observe_us"]
    table["rollout_cpu_us"] = cost["rollout_us"]
    table["memory_kb"] = cost["memory_kb"]
    episodes = per_episode(samples)
    episodes.insert(0, "estimator", estimator_cfg.name)
    atomic_write_text(out_dir / "horizons.csv", _csv(table))
    atomic_write_text(out_dir / "horizon_episodes.csv", _csv(episodes))
    atomic_write_text(out_dir / "coverage_joint.csv", _csv(joint))
    metadata = {
        **_provenance(HORIZON_SCHEMA, resolved, overrides, threads, started),
        "models": models_used(cfg),
        "risk": {
            "formula": "R(h) = sum_i P(E_i) * S(E_i)",
            "events": ["hit (cell right)", f"near (<= {cfg.risk.near_distance})", "miss"],
            "severities": list(cfg.risk.severities),
            "threshold": cfg.risk.threshold,
        },
        "cost": cost,
        "conformal": {
            "calibration": calibration.key,
            "calibration_path": str(calibration.path) if calibration.path else None,
            "calibration_world": calibration.spec["world"],
            "calibration_episodes": calibration.spec["episodes"],
            "alpha": cfg.conformal.alpha,
            "gamma": cfg.conformal.gamma,
            # Per horizon, one value per track-length bin and the pooled row last.
            "thresholds_split": scorer.split.T.tolist(),
            "levels_adaptive_end": scorer.adaptive.alphas.T.tolist(),
        },
        "columns": list(table.columns),
        "job": {"wall_s": job.wall_s, "process_cpu_s": job.cpu_s, "rss_peak_mb": job.rss_peak_mb},
    }
    atomic_write_json(out_dir / "metadata.json", metadata)
    _complete(out_dir, started, HORIZON_FILES)
    return table


def _inloop_table(inloop: dict[int, list[int]], labels: EpisodeLabels) -> pd.DataFrame:
    """In-loop accuracy of the estimating branch against steps since the x-agent was seen."""
    rows = [
        {
            "estimator": labels.estimator,
            "controller": labels.controller,
            "size": labels.size,
            "radius": labels.radius,
            "since_seen": since,
            "checks": n,
            "hits": hits,
            "cell_accuracy": hits / n,
            "manhattan_error": err / n,
        }
        for since, (n, hits, err) in sorted(inloop.items())
    ]
    columns = ["estimator", "controller", "size", "radius", "since_seen", "checks", "hits"]
    return pd.DataFrame(rows, columns=[*columns, "cell_accuracy", "manhattan_error"])


def write_episodes(
    out_dir: Path, table: pd.DataFrame, compress: bool, name: str = "episodes"
) -> str:
    """Write the episodes table (or another of its shape: ``name``) atomically; return its file
    name.

    ``compress``: ``episodes.csv.xz``, with the timing columns to 4 significant digits (their
    run-to-run noise is far larger) and every other column exact. xz writes no timestamp, so the
    same table always gives the same bytes.
    """
    if not compress:
        atomic_write_text(out_dir / f"{name}.csv", _csv(table))
        return f"{name}.csv"
    text = _csv(_round_timings(table))
    atomic_write_bytes(out_dir / f"{name}.csv.xz", lzma.compress(text.encode(), preset=9))
    return f"{name}.csv.xz"


def _round_timings(table: pd.DataFrame) -> pd.DataFrame:
    """The table with its timing columns rounded to 4 significant digits."""
    out = table.copy()
    for column in TIMING_COLUMNS:
        if column in out:
            out[column] = [float(f"{v:.4g}") for v in out[column]]
    return out


def _csv(table: pd.DataFrame) -> str:
    buf = io.StringIO()
    table.to_csv(buf, index=False, float_format="%.9g")
    return buf.getvalue()
