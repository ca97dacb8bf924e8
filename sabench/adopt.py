"""``estimator.model=PATH`` / ``controller.model=PATH``: run with a saved model named by its path.

A model is normally found by the key of the config that made it (:mod:`sabench.models`), which
asks the user to re-type every training key. With ``model`` set, the model's sidecar is read
before the config is checked and its settings are written into the config: they win over the
option's defaults and are recorded with the job (``metadata.json``'s config). A key the user set
to another value than the model's is refused, as are a model of another kind, and a DQN of
another radius (its observation size) or decision flow. The model's folder becomes
``model_dir``, so loading goes through the store's usual checks (sidecar, checksum, shapes).

:func:`sabench.config.to_run_config` calls both steps, handing in what they need of the config
(the option registries, the run's decision flow), so that nothing here imports the config back.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from omegaconf import DictConfig, OmegaConf, open_dict

from sabench.errors import ConfigError

if TYPE_CHECKING:
    from sabench.controllers.base import FlowSettings

#: Spec keys that are not settings of the option (checked, never copied).
_CHECKED: frozenset[str] = frozenset({"radius", "flow"})


def sidecar_of(path: Path, key: str) -> dict[str, Any]:
    """The sidecar of the model at ``path`` (its ``.pt`` or its ``.json``).

    Raises:
        ConfigError: naming ``key`` and the path, if either file is missing or unreadable.
    """
    weights, sidecar = path.with_suffix(".pt"), path.with_suffix(".json")
    if not weights.exists():
        raise ConfigError(f"'{key}' {str(path)!r}: no such model file ({weights.name})")
    if not sidecar.exists():
        raise ConfigError(
            f"'{key}' {str(path)!r}: no sidecar {sidecar.name} beside it (saved by "
            "`python -m sabench.train`)"
        )
    try:
        data = json.loads(sidecar.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ConfigError(f"'{key}' {str(path)!r}: unreadable sidecar ({err})") from None
    if not isinstance(data, dict) or "kind" not in data or "spec" not in data:
        raise ConfigError(f"'{key}' {str(path)!r}: the sidecar has no kind and spec")
    return data


def _plain(node: Any) -> Any:
    return OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else node


def adopt_models(cfg: DictConfig, defaults: dict[str, Any]) -> None:
    """Write the settings of ``estimator.model`` / ``controller.model`` into ``cfg`` (in place).

    Args:
        cfg: The composed run config.
        defaults: Option name -> its schema class (the registries), for the defaults a model's
            settings may replace.

    Raises:
        ConfigError: one line naming the key and what does not fit.
    """
    for group in ("estimator", "controller"):
        part = cfg.get(group)
        if part is None or not part.get("model"):
            continue
        key = f"{group}.model"
        path = Path(str(part.model))
        sidecar = sidecar_of(path, key)
        name = str(part.name)
        if sidecar["kind"] != name:
            raise ConfigError(
                f"'{key}' {str(path)!r} is a {sidecar['kind']} model; {group}={name} needs a "
                f"{name} model"
            )
        spec: dict[str, Any] = sidecar["spec"]
        if "radius" in spec and spec["radius"] != cfg.radius:
            r, want = spec["radius"], cfg.radius
            raise ConfigError(
                f"'{key}' {str(path)!r} sees a window of radius {r} (observation size "
                f"{(2 * r + 1) ** 2 + 2}); this run has radius {want} (needs "
                f"{(2 * want + 1) ** 2 + 2})"
            )
        schema_defaults = asdict(defaults[group][name]())
        with open_dict(part):
            _write(
                part,
                {k: v for k, v in spec.items() if k not in _CHECKED},
                schema_defaults,
                group,
                path,
            )
            part.model_dir = str(path.parent)


def _write(
    node: DictConfig, spec: dict[str, Any], defaults: dict[str, Any], prefix: str, path: Path
) -> None:
    """Set every leaf of ``spec`` in ``node``, refusing one the user set to another value."""
    for setting, value in spec.items():
        if setting not in node:
            continue
        child = node[setting]
        if isinstance(value, dict) and isinstance(child, DictConfig):
            _write(child, value, defaults.get(setting) or {}, f"{prefix}.{setting}", path)
            continue
        current = _plain(child)
        if current != value and current != defaults.get(setting):
            raise ConfigError(
                f"'{prefix}.{setting}' is {current!r} but the model {str(path)!r} was trained "
                f"with {value!r}; leave it unset to use the model's"
            )
        node[setting] = value


def check_adopted(cfg: Any, flow_settings: Callable[[Any], FlowSettings]) -> None:
    """After validation: the adopted model is the one the run's config asks for (its key).

    For the DQN this catches another decision flow (estimator, trust horizon), which is part
    of its key and cannot be taken from the model.

    Args:
        cfg: The validated run config.
        flow_settings: The run's decision flow from ``cfg``
            (:func:`sabench.config.flow_settings`); called only for an adopted controller, as
            ``trust_horizon=auto`` may read (or make) a calibration.

    Raises:
        ConfigError: naming the key and the two flows.
    """
    from sabench import models

    for group in ("estimator", "controller"):
        part = getattr(cfg, group)
        path = getattr(part, "model", None)
        if not path:
            continue
        sidecar = sidecar_of(Path(path), f"{group}.model")
        if group == "controller":
            flow = flow_settings(cfg)
            want = models.model_key(sidecar["kind"], part.spec(cfg.radius, flow))
        else:
            want = models.model_key(sidecar["kind"], part.spec())
        if sidecar.get("key") != want:
            theirs = sidecar["spec"].get("flow")
            ours = flow_settings(cfg).spec() if group == "controller" else None
            if theirs != ours:
                diff = _leaf_diff(theirs, ours)
                detail = "its decision flow differs: " + "; ".join(
                    f"{k} {a!r} (model) vs {b!r} (run)" for k, a, b in diff[:4]
                )
            else:
                detail = "its settings differ from this run's"
            raise ConfigError(f"'{group}.model' {path!r} does not fit this run: {detail}")


def _leaf_diff(a: Any, b: Any, prefix: str = "") -> list[tuple[str, Any, Any]]:
    """The dotted leaves where ``a`` and ``b`` differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for key in sorted(set(a) | set(b)):
            out += _leaf_diff(a.get(key), b.get(key), f"{prefix}{key}.")
        return out
    return [] if a == b else [(prefix.rstrip(".") or "flow", a, b)]
