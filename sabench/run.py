"""``python -m sabench.run``: run one job, or a sweep with ``-m`` or an ``experiment=`` preset.

Examples:
    python -m sabench.run                          # one job at the defaults
    python -m sabench.run -m radius=0,3,7 size=20,50
    python -m sabench.run experiment=paper_fig5    # a whole figure of the paper
    python -m sabench.run experiment=paper_fig4 hydra/launcher=joblib   # one job per core

Every point of the sweep is validated before any job starts (:mod:`sabench.preflight`); a bad
value is one line on stderr and exit status 2. A sweep's folder is named after its command line
(``outputs/multirun/radius=0,3,7``), so running the same command again resumes it: complete jobs
are kept, failed or unfinished ones run again, and a job folder whose config changed is refused.
A job that raises is recorded as failed (traceback in its status.json) and the others go on; the
command then exits with status 1. Each job writes its folder through :func:`sabench.runner.run_job`.
"""

from __future__ import annotations

import math
import os
import signal
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from sabench.config import register_configs, to_run_config
from sabench.errors import ConfigError, SabenchError
from sabench.paths import CONF_DIR
from sabench.preflight import Plan, check_folder_can_be_made, flags_first, job_dir_name, plan
from sabench.sweeps import job_label

# The runner (pandas, and torch where a model is used) is imported by the functions that run
# jobs: a bad key or value is reported before any of it is loaded (tests/test_cli_speed.py).

OmegaConf.register_new_resolver("sabench_job_dir", job_dir_name, replace=True)
register_configs()


def _say(message: str) -> None:
    print(f"sabench: {message}", file=sys.stderr, flush=True)


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="config")
def _job(cfg: DictConfig) -> float | None:
    from sabench.objective import evaluate
    from sabench.runner import run_job, summary_line
    from sabench.runner.status import job_state, mark_failed

    hc = HydraConfig.get()
    out_dir = Path(hc.runtime.output_dir)
    # Named as its folder is: without the keys that change no result (exclude_keys).
    exclude = list(hc.job.config.override_dirname.exclude_keys)
    name = job_label(list(hc.overrides.task), exclude) or out_dir.name
    multirun = hc.mode == RunMode.MULTIRUN
    kept = job_state(out_dir).state == "complete"
    try:
        run_cfg = to_run_config(cfg)
        table = run_job(
            run_cfg,
            out_dir,
            resolved=OmegaConf.to_container(cfg, resolve=True),  # type: ignore[arg-type]
            overrides=list(hc.overrides.task),
        )
    except Exception as err:
        if job_state(out_dir).state == "empty":  # failed before run_job wrote its marker
            mark_failed(out_dir, err)
        if not multirun:
            if isinstance(err, SabenchError):
                _say(f"error: {err}")
                raise SystemExit(2) from None
            raise
        # One failing job never stops the sweep: it is recorded and the others go on.
        _say(f"job {name} failed: {err} (traceback in {out_dir / 'status.json'})")
        # A sweeper that minimises reads a failed trial as NaN (optuna: a failed trial).
        return math.nan if cfg.get("objective") else None
    if kept:
        _say(f"job {name} is complete already: kept")
    elif multirun:
        _say(f"job {name}: {summary_line(run_cfg, table)}")
    else:
        _say(f"wrote {out_dir}: {summary_line(run_cfg, table)}")
    if run_cfg.objective is None:
        return None
    value = evaluate(run_cfg.objective, table)
    _say(f"job {name}: objective {run_cfg.objective} = {value:.6g}")
    return value


def _finish(result: Plan) -> int:
    """Exit status of a sweep: 1 if any job failed, naming them; 0 otherwise."""
    from sabench.runner.status import job_state

    dirs = result.job_dirs
    if result.sweeper and result.folder is not None and result.folder.exists():
        # The sweeper chose the jobs: they are the folders it made.
        dirs = sorted(d for d in result.folder.iterdir() if (d / ".hydra").is_dir())
    bad = [(d, job_state(d)) for d in dirs]
    bad = [(d, s) for d, s in bad if s.state != "complete"]
    for folder, state in bad:
        why = state.reason.splitlines()[0] if state.reason else ""
        _say(f"job {folder.name} is {state.state}: {why}")
    if result.folder is not None and result.folder.exists():
        os.utime(result.folder)  # the newest sweep for `python -m sabench.report`, even if kept
    if bad:
        _say(
            f"{len(bad)} of {len(dirs)} jobs are not complete in {result.folder}; "
            "fix the cause and run the same command again: complete jobs are kept"
        )
        return 1
    return 0


def _interrupt(signum: int, frame: object) -> None:
    """Ctrl-C: remember it (the runner checks between episodes), then interrupt as usual."""
    job = sys.modules.get("sabench.runner.job")
    if job is not None:  # before the runner is imported no job runs: nothing to tell
        job.INTERRUPT.set()
    raise KeyboardInterrupt


def _skip_hydra_batch_check() -> None:
    """Let Hydra's basic sweeper launch without composing every job's config first.

    Before launching a batch, the sweeper composes each job's config once in this process, one
    after another, only to check that it composes (``Sweeper.validate_batch_is_legal``); the
    launcher then composes it again where the job runs. The preflight has composed and checked
    every point already, so the first pass is skipped: at the 288 jobs of Fig. 4 it kept one core
    busy for over half a minute (about 0.1-0.25 s a job) before the first job started.
    """
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper

    def validated_by_preflight(self: BasicSweeper, batch: object) -> None:
        return None

    BasicSweeper.validate_batch_is_legal = validated_by_preflight  # type: ignore[method-assign]


def main() -> None:
    """Validate the whole command line, then hand it to Hydra."""
    signal.signal(signal.SIGINT, _interrupt)
    if "--help" in sys.argv[1:] or "-h" in sys.argv[1:]:
        from sabench.usage import help_text

        print(help_text(sys.argv[1:]))
        return
    argv = flags_first(sys.argv[1:])
    try:
        result = plan(argv)
        if result is not None and result.folder is not None:
            key = "hydra.sweep.dir" if result.multirun else "hydra.run.dir"
            check_folder_can_be_made(result.folder, key)
    except ConfigError as err:
        _say(f"error: {err}")
        raise SystemExit(2) from None
    except KeyboardInterrupt:
        _say("interrupted while checking the command line; nothing was run or written")
        raise SystemExit(130) from None
    for note in result.notes if result is not None else ():
        _say(note)
    if result is not None and result.folder is not None:
        # The folder the plan checked is the one Hydra gets: named after the command line when
        # none is given (so the same command resumes it), resolved when it holds ${...}.
        key = "hydra.sweep.dir" if result.multirun else "hydra.run.dir"
        argv = [a for a in argv if a.split("=", 1)[0] != key]
        folder = str(result.folder).replace("\\", "\\\\").replace("'", "\\'")
        argv.append(f"{key}='{folder}'")
    if result is not None and result.sampler_seed is not None:
        argv.append(f"hydra.sweeper.sampler.seed={result.sampler_seed}")
    if result is not None and result.sweeper:
        seeded = (
            f", its sampler seeded with seed={result.sampler_seed}"
            if result.sampler_seed is not None
            else ""
        )
        _say(
            f"a sweep by {result.sweeper} in {result.folder}: it chooses the points "
            f"({len(result.points)} settings checked before it starts{seeded})"
        )
    elif result is not None and result.multirun:
        kept = len(result.points) - result.to_run
        _say(
            f"{len(result.points)} jobs in {result.folder}: {result.to_run} to run"
            + (f", {kept} complete already (kept)" if kept else "")
        )
        from sabench.provenance import git_info

        now = git_info().get("commit") or "?"
        older = {c: n for c, n in result.kept_commits.items() if c != now}
        if older:
            which = ", ".join(f"{n} at {c[:12]}" for c, n in sorted(older.items()))
            _say(
                f"note: kept jobs were run at another commit than {now[:12]} ({which}); the "
                "report lists every commit, and a new hydra.sweep.dir runs them all afresh"
            )
    if result is not None and result.multirun:
        _skip_hydra_batch_check()
    sys.argv[1:] = argv
    try:
        _job()
    except KeyboardInterrupt:
        _say("interrupted; complete jobs are kept: run the same command again to resume")
        raise SystemExit(130) from None
    if result is not None and result.multirun:
        raise SystemExit(_finish(result))


if __name__ == "__main__":
    main()
