"""``python -m sabench.run --help``: the config groups a user chooses from, and the config.

Hydra's own ``--help`` lists every entry of a group, the internal schemas (``base_dijkstra``...)
among them; this one lists the options a user picks (a plugin's too, with ``hydra.searchpath``)
and the config the other arguments compose. ``--hydra-help`` is Hydra's.
"""

from __future__ import annotations

from collections.abc import Sequence

from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from sabench.config import register_configs
from sabench.text import plain

USAGE = """usage: python -m sabench.run [-m] [key=value ...] [group=option ...]

Runs one job, or with -m (or a preset, experiment=...) a sweep: one job per point of the
values given comma-separated (radius=0,3,7). Every point is checked before the first job runs.
Results go to outputs/run/<time>/ (one job) or outputs/multirun/<command line>/ (a sweep);
`python -m sabench.report` compiles them. docs/guide.md documents every key.
"""


def help_text(argv: Sequence[str]) -> str:
    """The help for a command line (its other arguments compose the config shown)."""
    from sabench.preflight import CONF_DIR
    from sabench.sweeps import group_options

    overrides = [a for a in argv if not a.startswith("-") and "=" in a and "," not in a]
    search = [a for a in overrides if a.startswith("hydra.searchpath=")]
    register_configs()
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        groups = group_options(search)
        try:
            cfg = compose("config", overrides=overrides)
            config = OmegaConf.to_yaml(cfg)
        except Exception as err:  # the help still lists the groups
            config = f"(the arguments do not compose: {str(err).splitlines()[0]})\n"
    lines = [plain(USAGE), "== Config groups (group=option) ==", ""]
    lines += [f"{group}: {', '.join(options)}" for group, options in groups.items()]
    lines += ["", "== Config (key=value; this command line's) ==", "", config]
    lines += [
        "Every key above is set as key=value (a nested one with dots: env.n_xagents=3). An",
        "option of a group has keys of its own: name it to see them, e.g.",
        "`python -m sabench.run controller=dqn --help`.",
        "",
        "Hydra's own flags and help: --hydra-help",
    ]
    return "\n".join(lines)
