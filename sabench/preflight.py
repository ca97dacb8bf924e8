"""Check every point of a sweep before Hydra starts any job.

``python -m sabench.run -m radius=0,3,-1`` must fail with one clear line before the first job
writes anything, so no result folder that looks like a result is left behind. This module
expands the command line's sweep the way Hydra's basic sweeper does, composes every point and
validates it with :func:`sabench.config.to_run_config`.
"""

from __future__ import annotations

import difflib
import os
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override
from hydra.errors import HydraException, MissingConfigException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from sabench.config import RunConfig, flow_settings, register_configs, to_run_config
from sabench.errors import ConfigError, ResultsError
from sabench.jobfolder import check_folder, recorded_git
from sabench.paths import CONF_DIR
from sabench.sweeps import (
    check_swept_group_keys,
    expand,
    group_options,
    job_dir_name,
    job_label,
    job_subdir,
    other_sweep_note,
    sampled_points,
    search_dirs,
    sweep_name,
)

__all__ = [
    "CONF_DIR",
    "Plan",
    "check_folder_can_be_made",
    "expand",
    "flags_first",
    "job_dir_name",
    "plan",
    "preflight",
    "split_argv",
]

#: The folder of the YAML configs (``conf/`` at the top of the checkout).
#: Hydra flags after which the command is not a run (help, config printing, completion).
_NOT_A_RUN = {
    "-h",
    "--help",
    "--hydra-help",
    "--version",
    "-i",
    "--info",
    "-c",
    "--cfg",
    "-sc",
    "--shell-completion",
    "--experimental-rerun",
    "-cp",
    "--config-path",
    "-cd",
    "--config-dir",
}
#: Hydra flags that take the next argument as their value.
_WITH_VALUE = {"-cn", "--config-name", "-p", "--package"}


def split_argv(argv: Sequence[str]) -> tuple[bool, str, list[str]] | None:
    """``(multirun, config_name, overrides)`` of a command line, or None if it is not a run."""
    multirun = False
    config_name = "config"
    overrides: list[str] = []
    args = iter(argv)
    for arg in args:
        flag = arg.split("=", 1)[0]
        if flag in _NOT_A_RUN:
            return None
        if flag in ("-m", "--multirun"):
            multirun = True
        elif flag in _WITH_VALUE:
            value = arg.split("=", 1)[1] if "=" in arg else next(args, "")
            if flag in ("-cn", "--config-name"):
                config_name = value
        elif arg.startswith("-"):
            continue
        else:
            overrides.append(arg)
    return multirun, config_name, overrides


def flags_first(argv: Sequence[str]) -> list[str]:
    """``argv`` with Hydra's flags moved before the overrides.

    Hydra's argument parser stops at the first override, so ``task=horizon -m estimator=a,b``
    would fail; the order of flags among themselves and of overrides among themselves is kept.
    """
    flags: list[str] = []
    overrides: list[str] = []
    args = iter(argv)
    for arg in args:
        flag = arg.split("=", 1)[0]
        if flag in _WITH_VALUE or flag in ("-c", "--cfg", "-p", "--package", "-sc"):
            flags.append(arg)
            if "=" not in arg:
                value = next(args, None)
                if value is not None:
                    flags.append(value)
        elif arg.startswith("-"):
            flags.append(arg)
        else:
            overrides.append(arg)
    return flags + overrides


def _leaf_keys(node: DictConfig, prefix: str = "") -> Iterator[str]:
    for key in node:
        path = f"{prefix}{key}"
        child = node._get_node(key)
        if isinstance(child, DictConfig):
            yield from _leaf_keys(child, f"{path}.")
        else:
            yield path


def _base(
    config_name: str,
    choices: tuple[str, ...],
    bases: dict[tuple[str, ...], DictConfig],
    search: Sequence[str] = (),
) -> DictConfig:
    """The config composed from the group choices alone (``controller=dqn``), once per choices."""
    if choices not in bases:
        bases[choices] = compose(config_name, overrides=[*search, *choices] or None)
    return bases[choices]


def _check_keys(
    point: list[Override],
    groups: dict[str, list[str]],
    config_name: str,
    search: list[str],
    bases: dict[tuple[str, ...], DictConfig] | None = None,
) -> None:
    """Unknown keys and group options, with a suggestion, before Hydra's own messages."""
    for override in point:
        key = override.get_key_element()
        if key.lstrip("+~").startswith("hydra"):
            continue
        if override.is_add() or override.is_force_add():
            raise ConfigError(
                f"'{override.input_line}' adds a key sabench does not read; set an existing key "
                "(`python -m sabench.run --cfg job` lists them)"
            )
        if override.is_delete():
            continue
        if key in groups:
            value = override.get_value_element_as_str()
            if value not in groups[key]:
                raise _unknown_option(key, value, groups[key], search)
    choices = tuple(o.input_line for o in point if o.get_key_element() in groups)
    base = _base(config_name, choices, {} if bases is None else bases, search)
    keys = list(_leaf_keys(base))
    for override in point:
        key = override.get_key_element()
        if key.startswith("hydra") or key in groups or override.is_add() or override.is_force_add():
            continue
        if OmegaConf.select(base, key, default=_ABSENT) is _ABSENT:
            owners = _options_with(key, groups, config_name, search)
            if owners:
                group = key.split(".", 1)[0]
                raise ConfigError(
                    f"'{key}' (in '{override.input_line}') is a key of "
                    f"{' and '.join(f'{group}={o}' for o in owners)}, not of "
                    f"{group}={base[group].name}; choose that option ({group}={owners[0]} "
                    f"{override.input_line})"
                )
            # A misspelt group (estimater=gru) is nearer a group's name than its keys.
            near = difflib.get_close_matches(key, list(groups), n=1, cutoff=0.75)
            near = (
                near
                or [k for k in keys if k.endswith(f".{key}")]
                or difflib.get_close_matches(key, keys, n=3, cutoff=0.6)
            )
            where = f"unknown key '{key}' (in '{override.input_line}')"
            if near:
                raise ConfigError(
                    f"{where}; did you mean {' or '.join(repr(k) for k in near)}? "
                    f"({_LISTS_KEYS} lists every key and group)"
                )
            raise ConfigError(f"{where}; {_LISTS_KEYS} lists every key and group")


#: The command whose help lists the groups' options and the config's keys (sabench.usage).
_LISTS_KEYS = "`python -m sabench.run --help`"
#: The groups a user's own class may be an option of (a ``_target_`` YAML, sabench.plugins).
_PLUGIN_GROUPS = ("controller", "estimator", "sensing")


def _unknown_option(
    group: str, value: str, options: list[str], search: Sequence[str] = ()
) -> ConfigError:
    """The error of ``group=value`` for a value not among the group's ``options``.

    A near miss of an option (``controller=gam``, ``experiment=fig5``) gets a did-you-mean;
    anything else, in a group that takes a class of one's own, is taken for such an option given
    without the search path that holds its YAML.
    """
    message = f"'{group}' must be one of {options} (got {value!r})"
    near = difflib.get_close_matches(value, options, n=2, cutoff=0.6)
    near = near or [o for o in options if value and value in o][:2]
    if near:
        return ConfigError(f"{message}; did you mean {' or '.join(repr(o) for o in near)}?")
    if group not in _PLUGIN_GROUPS:
        return ConfigError(message)
    dirs = search_dirs(list(search))
    if dirs:
        return ConfigError(
            f"{message}; no folder of hydra.searchpath "
            f"({', '.join(str(d) for d in dirs)}) has {group}/{value}.yaml"
        )
    return ConfigError(
        f"{message}; an option of your own needs its config folder on the search path, "
        f"hydra.searchpath=[file://$PWD/myconf] with myconf/{group}/{value}.yaml "
        '(docs/guide.md "Your own method")'
    )


def _options_with(
    key: str, groups: dict[str, list[str]], config_name: str, search: list[str]
) -> list[str]:
    """The options of ``key``'s group that have ``key`` (``controller.chi``: game)."""
    group = key.split(".", 1)[0]
    if group not in groups or group in ("experiment", "env"):
        return []
    owners = []
    for option in groups[group]:
        try:
            cfg = compose(config_name, overrides=[*search, f"{group}={option}"])
        except (HydraException, OmegaConfBaseException):
            continue
        if OmegaConf.select(cfg, key, default=_ABSENT) is not _ABSENT:
            owners.append(option)
    return owners


_ABSENT = object()


def _describe(err: BaseException, line: str) -> str:
    cause: BaseException | None = err
    while cause is not None:
        if isinstance(cause, OmegaConfBaseException):
            key = getattr(cause, "full_key", None) or line.split("=", 1)[0]
            msg = str(getattr(cause, "msg", cause)).splitlines()[0]
            return f"bad value for '{key}' in '{line}': {msg}"
        cause = cause.__cause__
    return f"'{line}': {str(err).splitlines()[0]}"


@dataclass
class Plan:
    """What a command line will run, known before Hydra starts.

    Attributes:
        multirun: Whether it is a sweep (``-m`` or a preset with ``hydra.mode: MULTIRUN``).
        points: Each job's overrides, in launch order.
        folder: The sweep folder (or the single run's folder; None: a new timestamped one).
        sweep_dir_given: Whether the command line named the folder itself.
        job_dirs: Each job's folder (empty for a single run in a new folder).
        states: Each job folder's state (:func:`sabench.jobfolder.job_state`).
        kept_commits: The git commits the complete (kept) jobs were run at, with their counts.
        notes: One line each about settings that change nothing (said once per command).
    """

    multirun: bool
    points: list[list[str]]
    folder: Path | None = None
    sweep_dir_given: bool = False
    job_dirs: list[Path] = field(default_factory=list)
    states: list[str] = field(default_factory=list)
    kept_commits: dict[str, int] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    #: The sweeper's class name when it is not Hydra's basic one (it chooses the points: then
    #: ``points`` are only the values checked, and ``job_dirs`` stays empty).
    sweeper: str | None = None
    #: The seed the sweeper's sampler is to get (``hydra.sweeper.sampler.seed``): the run's
    #: ``seed``, so the same command chooses the same points; None where the sampler takes no
    #: seed or the command line or its preset gave it one.
    sampler_seed: int | None = None

    @property
    def to_run(self) -> int:
        """Jobs that will run (the rest are complete and kept)."""
        return sum(state != "complete" for state in self.states) + (
            len(self.points) - len(self.states)
        )


def _given_dir(overrides: list[str], key: str) -> Path | None:
    for line in overrides:
        k, _, value = line.partition("=")
        if k == key and value:
            return Path(value.strip("'\""))
    return None


def _check_existing(job_dir: Path, cfg: DictConfig, where: str) -> str:
    """The state of an existing job folder (:func:`sabench.jobfolder.check_folder`)."""
    try:
        config = OmegaConf.to_container(cfg, resolve=True)
        return check_folder(job_dir, config).state  # type: ignore[arg-type]
    except ResultsError as err:
        raise ConfigError(f"{err}{where}") from None


def _check_models(cfg: object, point: list[str]) -> None:
    """With ``train_if_missing=false``, the saved model must exist before any job starts."""
    for group in ("controller", "estimator"):
        part = getattr(cfg, group)
        if getattr(part, "train_if_missing", True) or not hasattr(part, "model_path"):
            continue
        path = (
            part.model_path(cfg.radius, flow_settings(cfg))  # type: ignore[attr-defined]
            if group == "controller"
            else part.model_path()  # type: ignore[attr-defined]
        )
        if not path.exists():
            args = " ".join(p for p in point if not p.startswith("hydra"))
            raise ConfigError(
                f"no saved {part.name} model {path.name} for this config and "
                f"{group}.train_if_missing=false; train it with `python -m sabench.train {args}`"
            )


def _compose_point(
    config_name: str,
    user: list[str],
    groups: dict[str, list[str]],
    bases: dict[tuple[str, ...], DictConfig],
    search: Sequence[str] = (),
) -> DictConfig:
    """Hydra's composition of one job, composing once per combination of group choices.

    A full ``compose`` costs about a quarter of a second, which a 288-job sweep would pay 288
    times. The group choices (``controller=dqn``) pick the config files; every other override of
    a job only sets a value, which Hydra does by ``OmegaConf.update(cfg, key, value, merge=True)``
    after composing, and so does this. Anything else (``~key``) takes Hydra's own path.
    """
    parsed = OverridesParser.create().parse_overrides(user)
    choices = tuple(o.input_line for o in parsed if o.get_key_element() in groups)
    values = [o for o in parsed if o.get_key_element() not in groups]
    if any(o.is_delete() or o.is_add() or o.is_force_add() for o in values):
        return compose(config_name, overrides=[*search, *user])
    cfg = _base(config_name, choices, bases, search).copy()
    for override in values:
        OmegaConf.update(cfg, override.get_key_element(), override.value(), merge=True)
    return cfg


def _no_effect(cfg: RunConfig, point: list[str]) -> list[str]:
    """Notes on settings of one job that change none of its outcomes."""
    if cfg.task != "navigate" or cfg.controller.name != "dijkstra":
        return []
    notes = []
    if cfg.estimator.name != "none":
        notes.append(
            f"note: estimator={cfg.estimator.name} changes no outcome under controller=dijkstra "
            "(the shortest path ignores what it sees and believes); it only costs decision CPU"
        )
    keys = {line.lstrip("+").split("=", 1)[0] for line in point}
    if "radius" in keys:
        notes.append(
            "note: radius changes no outcome under controller=dijkstra (the shortest path ignores "
            "what it sees); choose controller=game or dqn to see the radius trade-off"
        )
    return notes


def check_folder_can_be_made(folder: Path, key: str) -> None:
    """Refuse an output folder that cannot be created, before anything is written.

    The folder, or its nearest existing ancestor, must be a folder in which a new folder can be
    made (tried with a temporary one, removed at once: nothing is left behind).

    Raises:
        ConfigError: naming the key, the folder and why.
    """
    base = folder.absolute()
    while not base.exists():
        base = base.parent
    if not base.is_dir():
        raise ConfigError(f"'{key}' {str(folder)!r} cannot be made: {base} is not a folder")
    try:
        probe = tempfile.mkdtemp(prefix=".sabench-probe-", dir=base)
    except OSError as err:
        raise ConfigError(
            f"'{key}' {str(folder)!r}: nothing can be written in {base} "
            f"({err.strerror or err}); choose a folder you can write to"
        ) from None
    os.rmdir(probe)


def plan(argv: Sequence[str]) -> Plan | None:
    """Validate every job a command line would start and say where each one goes.

    Returns:
        The plan, or None when the command line is not a run (``--help``, ``--cfg``...).

    Raises:
        ConfigError: naming the key, the value and what is allowed, for the first bad point;
            or a job folder that holds a complete job of another config.
    """
    split = split_argv(argv)
    if split is None:
        return None
    multirun, config_name, overrides = split
    register_configs()
    parser = OverridesParser.create()
    try:
        parsed = parser.parse_overrides(overrides)
    except HydraException as err:
        raise ConfigError(str(err).splitlines()[0]) from None
    search = [
        o.input_line
        for o in parsed
        if o.get_key_element() == "hydra.searchpath" and not o.is_sweep_override()
    ]
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        groups = group_options(search)
        for override in parsed:
            if override.get_key_element() == "experiment" and override.is_sweep_override():
                raise ConfigError(
                    f"'{override.input_line}': run one experiment at a time "
                    f"(one of {groups['experiment']})"
                )
        # The preset (experiment=...) may make the command a sweep and add swept keys.
        choices = [
            o.input_line
            for o in parsed
            if o.get_key_element() in groups and not o.is_sweep_override()
        ]
        for line in choices:
            key, _, value = line.partition("=")
            if value not in groups[key]:
                raise _unknown_option(key, value, groups[key], search)
        # Hydra's own keys given on the command line (folder names, launcher) count too.
        hydra_lines = [
            o.input_line
            for o in parsed
            if o.get_key_element().startswith("hydra") and not o.is_sweep_override()
        ]
        try:
            head = compose(
                config_name, overrides=[*choices, *hydra_lines] or None, return_hydra_config=True
            )
        except (HydraException, OmegaConfBaseException) as err:
            raise ConfigError(_describe(err, " ".join([*choices, *hydra_lines]))) from None
        params = [f"{k}={v}" for k, v in (head.hydra.sweeper.get("params") or {}).items()]
        multirun = multirun or str(head.hydra.mode) in ("MULTIRUN", "RunMode.MULTIRUN")
        exclude = list(head.hydra.job.config.override_dirname.exclude_keys)
        sweeps = [o.input_line for o in parsed if o.is_sweep_override()]
        if sweeps and not multirun:
            raise ConfigError(f"'{sweeps[0]}' is a sweep; add -m to run one job per value")
        sweeper = str(head.hydra.sweeper.get("_target_", ""))
        own_choice = multirun and not sweeper.endswith("BasicSweeper")
        if own_choice:
            # Another sweeper (optuna...) chooses its points: check the fixed values and the
            # ends or values of every swept key; its jobs' folders are known only as it runs.
            points = sampled_points([*params, *overrides])
        else:
            points = (
                expand([*params, *overrides], multirun) if multirun else expand(overrides, False)
            )
        if multirun:
            check_swept_group_keys(parsed, params, groups, head)
        for line in hydra_lines:
            if line.split("=", 1)[0] == "hydra.sweep.subdir":
                raise ConfigError(
                    f"'{line}': sabench names each job's folder after its overrides, and resuming "
                    "a sweep relies on it; move the sweep with hydra.sweep.dir instead"
                )
        # Every point's config first, then the folders: a bad key or value is reported before
        # the job folders are read.
        checked: set[tuple[str, ...]] = set()
        bases: dict[tuple[str, ...], DictConfig] = {}
        composed: list[tuple[list[str], DictConfig, str]] = []
        notes: list[str] = []
        for point in points:
            point_parsed = parser.parse_overrides(point)
            key_choices = tuple(o.input_line for o in point_parsed if o.get_key_element() in groups)
            if key_choices not in checked:  # keys depend only on the group choices
                _check_keys(point_parsed, groups, config_name, search, bases)
                checked.add(key_choices)
            user = [o for o in point if not o.lstrip("+~").startswith("hydra")]
            try:
                cfg = _compose_point(config_name, user, groups, bases, search)
            except MissingConfigException as err:
                raise ConfigError(str(err).splitlines()[0]) from None
            except (HydraException, OmegaConfBaseException) as err:
                raise ConfigError(_describe(err, " ".join(user))) from None
            where = f" (job {job_label(point, exclude)})" if len(points) > 1 else ""
            try:
                run_cfg = to_run_config(cfg)
                _check_models(run_cfg, point)
            except ConfigError as err:
                raise ConfigError(f"{err}{where}") from None
            for note in _no_effect(run_cfg, point):
                if note not in notes:
                    notes.append(note)
            composed.append((point, cfg, where))
        dir_key = "hydra.sweep.dir" if multirun else "hydra.run.dir"
        given = _given_dir(overrides, dir_key)
        if given is not None and "${" in str(given):
            # ${oc.env:SCRATCH}/..., ${now:...}: resolved once here, and Hydra is handed the
            # resolved folder, so the plan and the run agree on it.
            try:
                given = Path(str(OmegaConf.select(head, dir_key)))
            except OmegaConfBaseException as err:
                raise ConfigError(_describe(err, f"{dir_key}={given}")) from None
        folder = given or (Path("outputs/multirun") / sweep_name(overrides) if multirun else None)
        result = Plan(multirun, points, folder, given is not None)
        if multirun and folder is not None:
            note = other_sweep_note(folder, overrides)
            if note:
                result.notes.append(note)
        if own_choice:
            result.sweeper = sweeper.rsplit(".", 1)[-1]
            result.sampler_seed = _sampler_seed(head, parsed, int(composed[0][1].seed))
        result.notes += [note for note in notes if note not in result.notes]
        if folder is not None and not own_choice:
            dirname = head.hydra.job.config.override_dirname
            seps = (str(dirname.item_sep), str(dirname.kv_sep))
            _read_job_folders(result, composed, exclude, seps)
    return result


def _sampler_seed(head: DictConfig, parsed: list[Override], seed: int) -> int | None:
    """``seed`` for the sweeper's sampler, unless it takes none or was given one.

    Optuna's samplers draw their points from an unseeded generator by default, so the same
    command would tune through other points each time; seeded with the run's ``seed`` it repeats
    (for one trial at a time: parallel trials finish in any order).

    Args:
        head: The command line's config with Hydra's (``hydra.sweeper.sampler``).
        parsed: The command line's overrides.
        seed: The run's seed (of the first point checked).
    """
    sampler = head.hydra.sweeper.get("sampler")
    if not isinstance(sampler, DictConfig) or "seed" not in sampler:
        return None  # no sampler, or one without a seed (GridSampler)
    if sampler.get("seed") is not None:
        return None  # the preset's
    if any(o.get_key_element().lstrip("+~") == _SAMPLER_SEED for o in parsed):
        return None  # the user's own, even null
    return seed


#: The optuna sweeper's key of its sampler's seed (hydra-optuna-sweeper 1.2).
_SAMPLER_SEED = "hydra.sweeper.sampler.seed"


def _read_job_folders(
    result: Plan,
    composed: list[tuple[list[str], DictConfig, str]],
    exclude: list[str],
    seps: tuple[str, str],
) -> None:
    """Fill ``result``'s job folders, their states and the kept jobs' commits.

    Args:
        result: The plan, with its folder set.
        composed: Each point's overrides, composed config and ``(job ...)`` suffix for errors.
        exclude: Keys left out of job folder names (``hydra.job.config...exclude_keys``).
        seps: Hydra's ``item_sep`` and ``kv_sep`` of folder names.

    Raises:
        ConfigError: a job folder that holds a complete job of another config.
    """
    assert result.folder is not None  # the caller checks
    for point, cfg, where in composed:
        if result.multirun:
            job_dir = result.folder / job_subdir(point, exclude, *seps)
        else:
            job_dir = result.folder
        result.job_dirs.append(job_dir)
        result.states.append(_check_existing(job_dir, cfg, where))
        if result.states[-1] == "complete":
            commit = (recorded_git(job_dir) or {}).get("commit") or "?"
            result.kept_commits[commit] = result.kept_commits.get(commit, 0) + 1


def preflight(argv: Sequence[str]) -> int:
    """Validate every job a command line would start; return how many there are (0: not a run).

    Raises:
        ConfigError: see :func:`plan`.
    """
    result = plan(argv)
    return 0 if result is None else len(result.points)
