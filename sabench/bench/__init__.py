"""``python -m sabench.bench``: how fast the env and the runner are, as tables.

A benchmark, not a test: nothing here asserts a time. Machines are noisy, so every table also
gives a ratio to a reference measured in the same run (a bare numpy grid step with no x-agent
and no line of sight, the floor any grid env in Python pays).

Examples:
    python -m sabench.bench                     # every section, about 25 minutes on 2 cores
    python -m sabench.bench --sections micro    # the CLI, env, runner, controller tables (1.5 min)
    python -m sabench.bench --sections presets  # the paper presets end to end (about 8 min)
    python -m sabench.bench --sections train    # training every model they need (about 15 min)
    python -m sabench.bench --quick             # shorter micro runs, for a smoke check

The ``micro`` section opens with the command line's table: how long ``python -m sabench.run``
takes from start to the error of a bad key or value, and to its ``--help``.
The ``presets`` and ``train`` sections run the real commands (``python -m sabench.run
experiment=paper_fig5 hydra/launcher=joblib``, ``python -m sabench.train ...``) into a temporary
folder and time them from outside, start-up and Hydra's launching included.
"""

from sabench.bench.cli import CLI_CASES, bench_cli
from sabench.bench.deciders import (
    CONTROLLER_CASES,
    ESTIMATOR_ROWS,
    GOAL_CASES,
    bench_controllers,
    bench_dqn_inference,
    bench_estimators,
    bench_goal,
)
from sabench.bench.env import (
    ENV_CASES,
    BareGrid,
    EnvCase,
    bench_env,
    bench_fields,
    bench_runner,
    bench_runner_parts,
)
from sabench.bench.presets import PRESETS, TRAININGS, bench_preset, bench_training

__all__ = [
    "CLI_CASES",
    "CONTROLLER_CASES",
    "ENV_CASES",
    "ESTIMATOR_ROWS",
    "GOAL_CASES",
    "PRESETS",
    "TRAININGS",
    "BareGrid",
    "EnvCase",
    "bench_cli",
    "bench_controllers",
    "bench_dqn_inference",
    "bench_env",
    "bench_estimators",
    "bench_fields",
    "bench_goal",
    "bench_preset",
    "bench_runner",
    "bench_runner_parts",
    "bench_training",
]
