"""What a sweep's command line expands to, and how its folders are named.

:func:`expand` gives every job's overrides the way Hydra's basic sweeper does;
:func:`sampled_points` the settings that check a sweep another sweeper (optuna) will choose the
points of. A sweep's folder is named after its command line (:func:`sweep_name`), a job's after
its overrides (:func:`job_subdir`), so that the same command resumes the same folders.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import IntervalSweep, Override
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from sabench.errors import ConfigError
from sabench.jobfolder import RESUME_NEUTRAL

_ABSENT = object()
#: The config groups of conf/ (each a folder of options; ``base_*`` are their schemas).
CONFIG_GROUPS: tuple[str, ...] = (
    "env",
    "controller",
    "estimator",
    "sensing",
    "perception",
    "regime",
    "experiment",
)


def sampled_points(overrides: list[str]) -> list[list[str]]:
    """The points that check a sweep another sweeper will choose from: the fixed overrides with
    every value of each choice or range, and both ends of each interval, of one swept key at a
    time (the others at their first value)."""
    parsed = OverridesParser.create().parse_overrides(overrides)
    fixed = [o.input_line for o in parsed if not o.is_sweep_override()]
    swept: list[tuple[str, list[str]]] = []
    for o in parsed:
        if not o.is_sweep_override():
            continue
        value = o.value()
        if isinstance(value, IntervalSweep):
            values = [_number(value.start), _number(value.end)]
        else:
            try:
                values = list(o.sweep_string_iterator())
            except Exception:  # a sweep type only its sweeper reads: leave it to the sweeper
                continue
        swept.append((o.get_key_element(), values))
    points = []
    for i, (key, values) in enumerate(swept):
        others = [f"{k}={v[0]}" for j, (k, v) in enumerate(swept) if j != i]
        points += [[*fixed, *others, f"{key}={v}"] for v in values]
    unique = list(dict.fromkeys(tuple(p) for p in points)) or [tuple(fixed)]
    return [list(p) for p in unique]


def _number(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else repr(float(x))


def expand(overrides: list[str], multirun: bool) -> list[list[str]]:
    """The override list of every job of a command line (one list without ``-m``)."""
    if not multirun:
        return [list(overrides)]
    parsed = OverridesParser.create().parse_overrides(overrides)
    return [list(p) for p in BasicSweeper.split_arguments(parsed, None)[0]]


#: Characters kept in a sweep folder's name (the rest become ``_``).
_SAFE = re.compile(r"[^A-Za-z0-9_.,=+-]")


def sweep_name(overrides: list[str]) -> str:
    """The folder name of a sweep under ``outputs/multirun/``: its command line, made safe.

    The same command line always names the same folder, so running it again resumes the sweep.
    Keys that change no result (``progress``, ``compress``) and Hydra's own keys stay out.
    """
    kept = sorted(
        o
        for o in overrides
        if not o.lstrip("+~").startswith("hydra") and o.split("=", 1)[0] not in RESUME_NEUTRAL
    )
    name = _SAFE.sub("_", ",".join(kept)) or "default"
    if len(name) > 120:
        digest = hashlib.sha256(name.encode()).hexdigest()[:10]
        name = f"{name[:100]}...{digest}"
    return name


def job_dir_name(dirname: str) -> str:
    """``hydra.sweep.subdir`` of a job from Hydra's ``override_dirname`` (the resolver
    ``sabench_job_dir``): ``default`` for none, and a ``/`` in a value (a path) becomes ``_``
    instead of nesting folders."""
    return dirname.replace("/", "_") or "default"


def _named(point: list[str], exclude: list[str]) -> list[str]:
    """The overrides that name a job: not Hydra's own, not the ``exclude`` keys."""
    return [
        o
        for o in point
        if not o.lstrip("+~").startswith("hydra") and o.split("=", 1)[0] not in exclude
    ]


def job_subdir(point: list[str], exclude: list[str], item_sep: str = ",", kv_sep: str = "=") -> str:
    """A job's folder inside the sweep folder, as Hydra names it (``hydra.sweep.subdir``: its
    ``override_dirname`` through :func:`job_dir_name`)."""
    lines = sorted(_named(point, exclude))
    return job_dir_name(item_sep.join(lines).replace("=", kv_sep))


def job_label(point: list[str], exclude: list[str]) -> str:
    """A job's name in the lines the run prints: its overrides in their order, with the keys
    its folder name leaves out (``exclude``: ``progress``, ``compress``, ``objective``; Hydra's
    own) left out too. Empty for a job of the defaults."""
    return ",".join(_named(point, exclude))


def check_swept_group_keys(
    parsed: list[Override], params: list[str], groups: dict[str, list[str]], head: DictConfig
) -> None:
    """Refuse a plain override of a key that only the swept options of its group have.

    Hydra composes a sweep's command line once, with the groups' defaults, before it sweeps; a
    plain ``sensing.shape=square`` beside ``sensing=risk,heading`` then meets ``sensing=fixed``,
    which has no ``shape``, and Hydra stops after the plan. A one-value sweep
    (``sensing.shape=choice(square)``) is applied per job instead.
    """
    swept = {o.get_key_element() for o in parsed if o.is_sweep_override()}
    swept |= {line.split("=", 1)[0] for line in params}
    for override in parsed:
        key = override.get_key_element()
        group = key.split(".", 1)[0]
        if (
            override.is_sweep_override()
            or group not in groups
            or group not in swept
            or key == group
            or override.is_add()
            or override.is_force_add()
            or override.is_delete()
        ):
            continue
        if OmegaConf.select(head, key, default=_ABSENT) is _ABSENT:
            value = override.get_value_element_as_str()
            raise ConfigError(
                f"'{override.input_line}': {group}={head[group].name} (the default, which Hydra "
                f"composes before sweeping {group}) has no '{key}'; write it as a sweep of one "
                f"value, '{key}=choice({value})', so that each job sets it"
            )


def other_sweep_note(folder: Path, overrides: list[str]) -> str | None:
    """A note when ``folder`` holds the sweep of another command line (its multirun.yaml)."""
    try:
        old = OmegaConf.load(folder / "multirun.yaml")
        before = [str(o) for o in OmegaConf.select(old, "hydra.overrides.task", default=[]) or []]
    except (OSError, OmegaConfBaseException):
        return None
    now = [o for o in overrides if not o.startswith("hydra.sweep.dir")]
    if not (folder / "multirun.yaml").exists() or sorted(before) == sorted(now):
        return None
    return (
        f"note: {folder} holds the sweep of another command line ({' '.join(before) or 'none'}); "
        "this one adds its jobs beside those, and multirun.yaml will name only this one. A job "
        "of the same settings under another folder name would be reported as duplicate "
        "episodes: give this sweep a hydra.sweep.dir of its own unless you mean to extend it"
    )


def search_dirs(lines: list[str]) -> list[Path]:
    """The folders of ``hydra.searchpath=[file://...]`` overrides (plugins' config folders)."""
    dirs = []
    for override in OverridesParser.create().parse_overrides(lines):
        value = override.value()
        for entry in value if isinstance(value, list) else [value]:
            entry = str(entry)
            if entry.startswith("file://"):
                dirs.append(Path(entry.removeprefix("file://")))
            elif "://" not in entry:
                dirs.append(Path(entry))
    return dirs


def group_options(search: list[str] | None = None) -> dict[str, list[str]]:
    """Each config group's options: the package's, and those of the search path's folders."""
    loader = GlobalHydra.instance().config_loader()
    groups = {
        group: sorted(o for o in loader.get_group_options(group) if not o.startswith("base_"))
        for group in CONFIG_GROUPS
    }
    for folder in search_dirs(search or []):
        for group, options in groups.items():
            extra = [p.stem for p in (folder / group).glob("*.yaml")]
            options[:] = sorted(set(options) | set(extra))
    return groups
