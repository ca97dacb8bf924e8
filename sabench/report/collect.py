"""Find the jobs under a run or sweep folder, check them, and load their episodes.

A job folder is one with a ``status.json`` (written by sabench when the job starts) or a
``.hydra/`` folder (written by Hydra when it launches the job). A sweep folder's
``multirun.yaml`` names the sweep, from which the jobs that should exist are known, so a job
that never started is reported as *missing* rather than silently absent.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import yaml
from omegaconf import OmegaConf

from sabench.errors import ResultsError
from sabench.jobfolder import job_state

#: Columns that identify one paired episode within a cell; a duplicate is refused.
EPISODE_KEY: tuple[str, ...] = (
    "controller",
    "estimator",
    "size",
    "radius",
    "n_xagents",
    "obstacle_density",
    "epsilon",
    "xagent_policy",
    "trust_horizon",
    "seed",
    "episode",
)


@dataclass
class Job:
    """One job folder and what state it is in.

    Attributes:
        path: The folder (None for a job of the sweep that has no folder).
        status: The state of :mod:`sabench.runner.status`: ``complete``, ``failed`` (raised),
            ``interrupted`` (stopped by Ctrl-C), ``running`` (started, never finished: killed, or
            still running), ``not started`` (no status.json: only Hydra's ``.hydra/``),
            ``corrupt`` (checksums do not match), or ``missing`` (a job of the sweep with no
            folder).
        overrides: The job's command-line overrides.
        error: Why it is not complete.
        config: The job's composed config, when one was written.
    """

    path: Path | None
    status: str
    overrides: list[str] = field(default_factory=list)
    error: str = ""
    config: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """The job's overrides joined, or its folder name."""
        if self.overrides:
            return ",".join(self.overrides)
        return self.path.name if self.path else "?"


def _yaml_loader() -> type:
    """libyaml's safe loader with OmegaConf's resolvers and constructors (its floats such as
    ``1e-3``, no timestamps), refusing duplicate keys as OmegaConf does: what
    :meth:`OmegaConf.load` reads, an order of magnitude faster."""
    from omegaconf._utils import get_yaml_loader

    plain = get_yaml_loader()

    class Loader(yaml.CSafeLoader):
        def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> Any:
            scalar = yaml.resolver.BaseResolver.DEFAULT_SCALAR_TAG
            keys = [k.value for k, _ in node.value if k.tag == scalar]
            if len(set(keys)) < len(keys):
                raise yaml.constructor.ConstructorError(
                    None, None, "found a duplicate key", node.start_mark
                )
            return super().construct_mapping(node, deep=deep)

    Loader.yaml_implicit_resolvers = plain.yaml_implicit_resolvers
    Loader.yaml_constructors = plain.yaml_constructors
    return Loader


_LOADER = _yaml_loader() if getattr(yaml, "CSafeLoader", None) else None


def _read_yaml(path: Path) -> Any:
    """A job's YAML file as OmegaConf reads it, interpolations unresolved (libyaml where it is
    installed; OmegaConf itself for a file it refuses, which then says why)."""
    if _LOADER is not None:
        try:
            return yaml.load(path.read_text(), Loader=_LOADER)
        except yaml.YAMLError:
            pass
    return OmegaConf.to_container(OmegaConf.load(path), resolve=False)


def _job(path: Path) -> Job:
    overrides_file = path / ".hydra" / "overrides.yaml"
    overrides = list(_read_yaml(overrides_file) or []) if overrides_file.exists() else []
    config_file = path / ".hydra" / "config.yaml"
    config = _read_yaml(config_file) if config_file.exists() else {}
    state = job_state(path)
    # The job's own state (an interrupted job is not a failed one); "empty" reads as what it is.
    status = {"empty": "not started"}.get(state.state, state.state)
    return Job(path, status, overrides, state.reason, config)


def episodes_file(path: Path) -> Path | None:
    """A job's episodes table: ``episodes.csv``, or ``episodes.csv.xz`` (None: another task)."""
    for name in ("episodes.csv", "episodes.csv.xz"):
        if (path / name).exists():
            return path / name
    return None


def _expected(sweep_dir: Path) -> list[list[str]] | None:
    """The override lists of every job of the sweep in ``sweep_dir`` (None: not a sweep)."""
    manifest = sweep_dir / "multirun.yaml"
    if not manifest.exists():
        return None
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    hydra_cfg = (_read_yaml(manifest) or {}).get("hydra", {})
    task = hydra_cfg.get("overrides", {}).get("task", [])
    # A preset's swept keys (hydra.sweeper.params) come first, as Hydra's basic sweeper has them.
    params = [f"{k}={v}" for k, v in ((hydra_cfg.get("sweeper") or {}).get("params") or {}).items()]
    parsed = OverridesParser.create().parse_overrides([*params, *(str(t) for t in task)])
    return [list(point) for point in BasicSweeper.split_arguments(parsed, None)[0]]


def find_jobs(root: Path) -> list[Job]:
    """Every job under ``root`` (a job folder, a sweep folder or a folder of sweeps).

    Raises:
        ResultsError: if ``root`` does not exist or holds no job.
    """
    if not root.exists():
        raise ResultsError(f"{root} does not exist")
    dirs = sorted(
        {p.parent for p in root.rglob("status.json")}
        | {p.parent.parent for p in root.rglob(".hydra/overrides.yaml")}
    )
    jobs = [_job(d) for d in dirs]
    sweep_dirs = sorted({p.parent for p in root.rglob("multirun.yaml")})
    if (root / "multirun.yaml").exists() and root not in sweep_dirs:
        sweep_dirs.append(root)
    for sweep in sweep_dirs:
        expected = _expected(sweep) or []
        found = {
            tuple(sorted(j.overrides))
            for j in jobs
            if j.path is not None and sweep in j.path.parents
        }
        for point in expected:
            if tuple(sorted(point)) not in found:
                jobs.append(Job(None, "missing", point, f"no job folder in {sweep}"))
    if not jobs:
        raise ResultsError(f"no sabench job under {root} (no status.json nor .hydra/ folder)")
    return jobs


#: Config keys that never split cells: they change no result (or, for ``seed`` in navigation
#: runs, index the paired episodes themselves).
NEUTRAL_KEYS: frozenset[str] = frozenset(
    {"progress", "record_steps", "torch_threads", "episodes", "task", "objective"}
)
#: Config keys that the result tables already carry as columns.
COLUMN_KEYS: frozenset[str] = frozenset(
    {
        "size",
        "radius",
        "trust_horizon",
        "env.n_xagents",
        "env.obstacle_density",
        "env.epsilon",
        "env.xagent_policy",
        "controller.name",
        "estimator.name",
        "estimator.update_every",
    }
)


def _flatten(node: Any, prefix: str = "") -> dict[str, str]:
    if isinstance(node, dict):
        out: dict[str, str] = {}
        for key, value in node.items():
            out.update(_flatten(value, f"{prefix}{key}."))
        return out
    return {prefix[:-1]: json.dumps(node, sort_keys=True)}


def job_config(job: Job) -> dict[str, str]:
    """The job's resolved config (from metadata.json) as flat ``dotted.key -> JSON value``
    (read once per version of the file: a report asks for it in several sections)."""
    if job.path is None:
        return {}
    file = job.path / "metadata.json"
    try:
        stat = file.stat()
    except FileNotFoundError:
        return {}
    return dict(_flat_config(file, stat.st_mtime_ns, stat.st_size))


@lru_cache(maxsize=8192)
def _flat_config(file: Path, mtime_ns: int, size: int) -> dict[str, str]:
    """:func:`job_config` of ``file`` as it was at ``mtime_ns`` and ``size`` (never changed:
    callers get a copy)."""
    meta = json.loads(file.read_text())
    out = _flatten(meta.get("config") or {})
    if (meta.get("config") or {}).get("trust_horizon") == "auto":
        # The column trust_horizon holds the resolved number, which an integer trust horizon of
        # another job may share: this key keeps the two apart.
        out["trust.source"] = json.dumps("auto")
    return out


def option_groups(configs: Iterable[dict[str, str]]) -> set[str]:
    """The config groups whose options carry a ``name`` (a flat config's ``<group>.name``): the
    groups of ``conf/`` that a sweep picks options of (``controller=game``, ``sensing=risk``)."""
    names = {k for c in configs for k in c if k.count(".") == 1 and k.endswith(".name")}
    return {k.split(".")[0] for k in names}


def varying_settings(
    jobs: list[Job], neutral: frozenset[str] = NEUTRAL_KEYS
) -> dict[str, dict[str, str]]:
    """Per job name, the config keys whose values differ between ``jobs`` (and are no column).

    A sweep over any key (``controller.chi=0,10``, ``estimator.process_var=0.1,1``) thus splits
    the report's cells instead of looking like duplicate episodes. A key a job lacks (another
    option's setting) reads ``-``.

    In a config group whose options carry a ``name`` (``controller``, ``estimator``,
    ``sensing``, ``perception``: :func:`option_groups`), an option's own keys split cells only
    when they differ between jobs of that option: between options the name already tells them
    apart, so ``-m perception=independent,shared`` varies ``perception.name`` alone, not the
    ``perception.range`` that only ``shared`` has.
    """
    configs = {job.name: job_config(job) for job in jobs}
    varying = [
        k
        for k in varying_keys(configs.values())
        if k not in neutral and k not in COLUMN_KEYS and not k.startswith("hydra")
    ]
    return {name: {k: c.get(k, "-") for k in varying} for name, c in configs.items()}


def varying_keys(configs: Iterable[dict[str, str]]) -> list[str]:
    """The flat config keys whose values differ between ``configs``, sorted; an option's own
    keys (:func:`option_groups`) count only when they differ between configs of that option.

    What the report (:func:`varying_settings`) and ``sabench.compare`` split cells by.
    """
    configs = list(configs)
    keys = sorted({k for c in configs for k in c})
    groups = option_groups(configs)

    def varies(key: str) -> bool:
        group = key.split(".", 1)[0]
        if group in groups and key != f"{group}.name":
            by_option: dict[str, set[str]] = {}
            for c in configs:
                by_option.setdefault(c.get(f"{group}.name", ""), set()).add(c.get(key, "-"))
            return any(len(values) > 1 for values in by_option.values())
        return len({c.get(key, "-") for c in configs}) > 1

    return [k for k in keys if varies(k)]


def setting_text(value: str) -> str:
    """A config value as a table shows it: a JSON string without its quotes (``"shared"`` ->
    ``shared``); numbers, ``null``, lists and the absent ``-`` as they are."""
    if value.startswith('"'):
        try:
            decoded = json.loads(value)
        except ValueError:
            return value
        if isinstance(decoded, str):
            return decoded
    return value


def add_settings(table: pd.DataFrame, settings: dict[str, dict[str, str]]) -> pd.DataFrame:
    """Add the varying config keys as columns (named by their dotted key) to a ``job`` table,
    each value as :func:`setting_text` shows it."""
    if table.empty:
        return table
    keys = sorted({k for s in settings.values() for k in s})
    codes, names = pd.factorize(table["job"])  # each job's value looked up once, not per row
    for key in keys:
        shown = {j: setting_text(s.get(key, "-")) for j, s in settings.items()}
        table[key] = np.array([shown.get(j, "-") for j in names], dtype=object)[codes]
    return table


#: Columns of episodes.csv added since results were first written: (column, the column it
#: follows, its value in a result written before it existed). Older results are read with it,
#: so a sweep resumed across the addition reports as one.
ADDED_COLUMNS: tuple[tuple[str, str, object], ...] = (
    # No risk budget before controller.max_risk: no step was forced.
    ("forced_steps", "estimate_hits", 0),
    # No perception_share before it was a column: empty, as under independent perception.
    ("perception_share", "perception_budget_cells", float("nan")),
)


def with_added_columns(table: pd.DataFrame) -> pd.DataFrame:
    """``table`` with each column of :data:`ADDED_COLUMNS` it lacks, at its place."""
    for column, after, value in ADDED_COLUMNS:
        if column not in table and after in table:
            table.insert(table.columns.get_loc(after) + 1, column, value)
    return table


#: Threads that read a source's episodes files.
READERS = min(4, os.cpu_count() or 1)


def read_tables(files: list[Path]) -> list[pd.DataFrame]:
    """Each CSV file (``.xz`` too) as ``pd.read_csv`` reads it, :data:`READERS` at a time:
    decompressing and parsing release the GIL."""
    with ThreadPoolExecutor(max_workers=READERS) as pool:
        return list(pool.map(_read_table, files))


def _read_table(file: Path) -> pd.DataFrame:
    """One file. In one piece (``low_memory=False``): a job's file is far below the parser's
    chunk, so the columns' types are those of the chunked reading."""
    return pd.read_csv(file, low_memory=False)


def load_episodes(jobs: list[Job]) -> pd.DataFrame:
    """The episodes of every complete job as one table, with a ``job`` column.

    Raises:
        ResultsError: if the jobs' schemas or columns differ, or an episode appears twice.
    """
    frames = []
    schemas: dict[tuple[str, tuple[str, ...]], list[str]] = {}
    found = [
        (job, job.path, file)
        for job in jobs
        if job.status == "complete"
        and job.path is not None
        # None: another task's job (task=horizon)
        and (file := episodes_file(job.path)) is not None
    ]
    tables = read_tables([file for *_, file in found])
    for (job, path, _), table in zip(found, tables, strict=True):
        meta = json.loads((path / "metadata.json").read_text())
        table = with_added_columns(table)
        signature = (str(meta.get("schema")), tuple(table.columns))
        schemas.setdefault(signature, []).append(job.name)
        table.insert(0, "job", job.name)
        frames.append(table)
    if len(schemas) > 1:
        parts = [
            f"{schema} with {len(cols)} columns in {names[0]}"
            + (f" (+{len(names) - 1} more)" if len(names) > 1 else "")
            for (schema, cols), names in schemas.items()
        ]
        raise ResultsError("mixed result schemas: " + "; ".join(parts) + "; report them apart")
    if not frames:
        return pd.DataFrame()
    episodes = pd.concat(frames, ignore_index=True)
    read = set(episodes["job"].unique())
    nav_jobs = [j for j in jobs if j.name in read]
    episodes = add_settings(episodes, varying_settings(nav_jobs, NEUTRAL_KEYS | {"seed"}))
    key = [k for k in EPISODE_KEY if k in episodes.columns]
    key += [c for c in episodes.columns if "." in c]
    dup = episodes.duplicated(subset=key, keep=False)
    if dup.any():
        first = episodes[dup].sort_values(key).head(2)
        names = sorted(set(first["job"]))
        where = " and ".join(names)
        why = (
            "two job folders with the same settings, as when two command lines share one "
            "hydra.sweep.dir (each keeps its job folders; multirun.yaml names only the last); "
            "move one sweep's jobs to a folder of its own or report them apart"
            if len(names) > 1
            else "report each run separately or give the runs different seeds"
        )
        raise ResultsError(
            f"{int(dup.sum())} duplicate episodes (same {', '.join(key)}), e.g. episode "
            f"{int(first['episode'].iloc[0])} of seed {int(first['seed'].iloc[0])} in {where}: "
            f"{why}"
        )
    return episodes
