"""Check every point of a sweep before Hydra starts any job.

``python -m sabench.run -m radius=0,3,-1`` must fail with one clear line before the first job
writes anything, so no result folder that looks like a result is left behind. This module
expands the command line's sweep the way Hydra's basic sweeper does, composes every point and
validates it with :func:`sabench.config.to_run_config`.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterator, Sequence
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override
from hydra.errors import HydraException, MissingConfigException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from sabench.config import register_configs, to_run_config
from sabench.errors import ConfigError

#: The folder of the YAML configs (``conf/`` at the top of the checkout).
CONF_DIR = Path(__file__).resolve().parents[1] / "conf"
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


def _groups() -> dict[str, list[str]]:
    loader = GlobalHydra.instance().config_loader()
    return {
        group: sorted(o for o in loader.get_group_options(group) if not o.startswith("base_"))
        for group in ("env", "controller", "estimator")
    }


def _check_keys(point: list[Override], groups: dict[str, list[str]], config_name: str) -> None:
    """Unknown keys and group options, with a suggestion, before Hydra's own messages."""
    choices = [o.input_line for o in point if o.get_key_element() in groups]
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
                raise ConfigError(f"'{key}' must be one of {groups[key]} (got {value!r})")
    base = compose(config_name, overrides=choices or None)
    keys = list(_leaf_keys(base))
    for override in point:
        key = override.get_key_element()
        if key.startswith("hydra") or key in groups or override.is_add() or override.is_force_add():
            continue
        if OmegaConf.select(base, key, default=_ABSENT) is _ABSENT:
            near = [k for k in keys if k.endswith(f".{key}")] or difflib.get_close_matches(
                key, keys, n=3, cutoff=0.6
            )
            hint = f"; did you mean {' or '.join(repr(k) for k in near)}?" if near else ""
            raise ConfigError(f"unknown key '{key}' (in '{override.input_line}'){hint}")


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


def expand(overrides: list[str], multirun: bool) -> list[list[str]]:
    """The override list of every job of a command line (one list without ``-m``)."""
    if not multirun:
        return [list(overrides)]
    parsed = OverridesParser.create().parse_overrides(overrides)
    return [list(p) for p in BasicSweeper.split_arguments(parsed, None)[0]]


def _check_output_dir(overrides: list[str]) -> None:
    """Refuse a given run or sweep folder that already holds results, before Hydra writes in it."""
    for line in overrides:
        key, _, value = line.partition("=")
        if key in ("hydra.run.dir", "hydra.sweep.dir") and value:
            folder = Path(value)
            if folder.exists() and next(folder.rglob("status.json"), None) is not None:
                raise ConfigError(
                    f"'{key}' {value} already holds results; choose a new folder or remove it "
                    "(results are never overwritten)"
                )


def _check_models(cfg: object, point: list[str]) -> None:
    """With ``train_if_missing=false``, the saved model must exist before any job starts."""
    for group in ("controller", "estimator"):
        part = getattr(cfg, group)
        if getattr(part, "train_if_missing", True) or not hasattr(part, "model_path"):
            continue
        path = part.model_path(cfg.radius) if group == "controller" else part.model_path()  # type: ignore[attr-defined]
        if not path.exists():
            args = " ".join(p for p in point if not p.startswith("hydra"))
            raise ConfigError(
                f"no saved {part.name} model {path.name} for this config and "
                f"{group}.train_if_missing=false; train it with `python -m sabench.train {args}`"
            )


def preflight(argv: Sequence[str]) -> int:
    """Validate every job a command line would start; return how many there are (0: not a run).

    Raises:
        ConfigError: naming the key, the value and what is allowed, for the first bad point.
    """
    split = split_argv(argv)
    if split is None:
        return 0
    multirun, config_name, overrides = split
    register_configs()
    parser = OverridesParser.create()
    try:
        parsed = parser.parse_overrides(overrides)
    except HydraException as err:
        raise ConfigError(str(err).splitlines()[0]) from None
    sweeps = [o.input_line for o in parsed if o.is_sweep_override()]
    if sweeps and not multirun:
        raise ConfigError(f"'{sweeps[0]}' is a sweep; add -m to run one job per value")
    _check_output_dir(overrides)
    points = expand(overrides, multirun)
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        groups = _groups()
        for point in points:
            point_parsed = parser.parse_overrides(point)
            _check_keys(point_parsed, groups, config_name)
            user = [o for o in point if not o.lstrip("+~").startswith("hydra")]
            try:
                cfg = compose(config_name, overrides=user)
            except MissingConfigException as err:
                raise ConfigError(str(err).splitlines()[0]) from None
            except (HydraException, OmegaConfBaseException) as err:
                raise ConfigError(_describe(err, " ".join(user))) from None
            where = f" (job {','.join(point)})" if len(points) > 1 else ""
            try:
                run_cfg = to_run_config(cfg)
                _check_models(run_cfg, point)
            except ConfigError as err:
                raise ConfigError(f"{err}{where}") from None
    return len(points)
