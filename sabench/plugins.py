"""Your own controller or estimator: a class in your module, a YAML in your config folder.

A plugin option is a YAML file in a ``controller/`` or ``estimator/`` folder of a config folder
put on Hydra's search path (``hydra.searchpath=[file://$PWD/myconf]``). Its ``_target_`` names
the class (``mymodule.MyController``), ``name`` the option (the value of the ``controller`` or
``estimator`` column), and every other key is passed to the class's constructor::

    # myconf/controller/mine.yaml
    _target_: mymodule.MyController
    name: mine
    caution: 2

The class implements :class:`sabench.controllers.Controller` (``reset(briefing, path)`` and
``act(percept, beliefs)``) or :class:`sabench.estimators.Estimator`; its inputs come from
:mod:`sabench.percept`. A controller's constructor may take ``radius`` (the run's radius is
passed when it does). Before any job starts the preflight imports the class and checks the keys
against its constructor, as it checks a built-in option: a missing module or class, a class of
the wrong kind or an unknown key is a one-line error.
"""

from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass, field
from typing import Any

from sabench.errors import ConfigError

#: The interface each group's plugin class implements (module, class).
INTERFACES: dict[str, tuple[str, str]] = {
    "controller": ("sabench.controllers.base", "Controller"),
    "estimator": ("sabench.estimators.base", "Estimator"),
}


@dataclass
class PluginConfig:
    """A plugin option: the class ``target`` of group ``group``, built with ``params``.

    Attributes:
        group: ``controller`` or ``estimator``.
        name: The option's name (its YAML's ``name``).
        target: ``module.Class`` (its YAML's ``_target_``).
        params: Every other key of its YAML, passed to the constructor.
        horizon: Estimators: horizons 1..H of a rollout (``params['horizon']``, default 10).
        update_every: Estimators: steps between two rollouts (default 1).
    """

    group: str
    name: str
    target: str
    params: dict[str, Any] = field(default_factory=dict)
    horizon: int = 10
    update_every: int = 1

    @classmethod
    def from_node(cls, group: str, node: dict[str, Any]) -> PluginConfig:
        """From a plugin YAML's keys (``_target_``, ``name`` and the rest)."""
        params = {k: v for k, v in node.items() if k not in ("_target_", "name")}
        name = node.get("name")
        if not isinstance(name, str) or not name:
            raise ConfigError(
                f"'{group}.name' must be set in the plugin's YAML ({node.get('_target_')})"
            )
        return cls(
            group=group,
            name=name,
            target=str(node["_target_"]),
            params=params,
            horizon=int(params.get("horizon", 10)),
            update_every=int(params.get("update_every", 1)),
        )

    def load_class(self) -> type:
        """The class ``target`` names.

        Raises:
            ConfigError: if the module or the class cannot be found, or it is of another kind.
        """
        key = f"'{self.group}._target_'"
        module_name, _, class_name = self.target.rpartition(".")
        if not module_name:
            raise ConfigError(f"{key} must be module.Class (got {self.target!r})")
        try:
            module = importlib.import_module(module_name)
        except ImportError as err:
            raise ConfigError(
                f"{key} {self.target!r}: cannot import {module_name} ({err}); run from the "
                "folder that holds it or put it on PYTHONPATH"
            ) from None
        found = getattr(module, class_name, None)
        if not inspect.isclass(found):
            raise ConfigError(f"{key} {self.target!r}: {module_name} has no class {class_name}")
        base_module, base_name = INTERFACES[self.group]
        base = getattr(importlib.import_module(base_module), base_name)
        if not issubclass(found, base):
            raise ConfigError(
                f"{key} {self.target!r} is not a {base_module.rsplit('.', 1)[0]}.{base_name}; "
                f"a {self.group} plugin subclasses it"
            )
        return found

    def validate(self) -> None:
        """Import the class and check the keys against its constructor.

        Raises:
            ConfigError: one line naming the key and what the class accepts.
        """
        cls = self.load_class()
        signature = inspect.signature(cls.__init__)
        accepted = [p for p in signature.parameters.values() if p.name != "self"]
        if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in accepted):
            return
        names = {p.name for p in accepted}
        for key in self.params:
            if key not in names:
                raise ConfigError(
                    f"unknown key '{self.group}.{key}' for {self.target} (its constructor takes "
                    f"{', '.join(sorted(names - {'radius'})) or 'no keys'})"
                )
        missing = [
            p.name
            for p in accepted
            if p.default is inspect.Parameter.empty
            and p.kind not in (inspect.Parameter.VAR_POSITIONAL,)
            and p.name not in self.params
            and not (self.group == "controller" and p.name == "radius")
        ]
        if missing:
            raise ConfigError(
                f"'{self.group}.{missing[0]}' is required by {self.target}; set it in the "
                "plugin's YAML"
            )

    def build(self, radius: int | None = None, flow: Any = None) -> Any:
        """An instance of the class: ``cls(**params)``, with ``radius`` for a controller that
        takes it."""
        cls = self.load_class()
        kwargs = dict(self.params)
        if self.group == "controller" and "radius" in inspect.signature(cls.__init__).parameters:
            kwargs["radius"] = radius
        instance = cls(**kwargs)
        if getattr(instance, "name", None) in (None, ""):
            instance.name = self.name
        return instance


def plugins_of(cfg: Any) -> None:
    """Replace every plugin node of a converted run config (a dict with ``_target_``) by its
    :class:`PluginConfig`, in place."""
    for group in INTERFACES:
        node = getattr(cfg, group, None)
        if isinstance(node, dict) and "_target_" in node:
            setattr(cfg, group, PluginConfig.from_node(group, node))


@dataclass
class ObjectConfig(PluginConfig):
    """A plugin given as an object, not a YAML: :func:`sabench.runner.run_agent`'s controller or
    estimator. ``build`` returns that very object (reset by the decision flow each episode)."""

    @classmethod
    def of(cls, group: str, obj: Any, name: str | None = None) -> ObjectConfig:
        """The config of ``obj``; its option name is ``name``, its ``name`` or its class's."""
        kind = type(obj)
        label = name or getattr(obj, "name", None) or kind.__name__.lower()
        made = cls(
            group=group,
            name=str(label),
            target=f"{kind.__module__}.{kind.__qualname__}",
            horizon=int(getattr(obj, "horizon", 10)),
            update_every=int(getattr(obj, "update_every", 1)),
        )
        made.__dict__["_object"] = obj  # not a field: the job records the config, not the object
        return made

    def load_class(self) -> type:
        return type(self.__dict__["_object"])

    def validate(self) -> None:
        base_module, base_name = INTERFACES[self.group]
        base = getattr(importlib.import_module(base_module), base_name)
        if not isinstance(self.__dict__["_object"], base):
            raise ConfigError(
                f"the {self.group} object {self.target} is not a "
                f"{base_module.rsplit('.', 1)[0]}.{base_name}"
            )

    def build(self, radius: int | None = None, flow: Any = None) -> Any:
        obj = self.__dict__["_object"]
        if getattr(obj, "name", None) in (None, ""):
            obj.name = self.name
        return obj
