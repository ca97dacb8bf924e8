"""``python -m sabench.bench``: how fast the env and the runner are, as tables.

A benchmark, not a test: nothing here asserts a time. Machines are noisy, so every table also
gives a ratio to a reference measured in the same run (a bare numpy grid step with no x-agent
and no line of sight, the floor any grid env in Python pays).

Examples:
    python -m sabench.bench                     # every section, about 17 minutes on 2 cores
    python -m sabench.bench --sections micro    # the env, runner and controller tables (1 min)
    python -m sabench.bench --sections presets  # the paper presets end to end (about 5 min)
    python -m sabench.bench --sections train    # training every model they need (about 11 min)
    python -m sabench.bench --quick             # shorter micro runs, for a smoke check

The ``presets`` and ``train`` sections run the real commands (``python -m sabench.run
experiment=paper_fig5 hydra/launcher=joblib``, ``python -m sabench.train ...``) into a temporary
folder and time them from outside, start-up and Hydra's launching included.
"""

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
    "CONTROLLER_CASES",
    "ENV_CASES",
    "ESTIMATOR_ROWS",
    "GOAL_CASES",
    "PRESETS",
    "TRAININGS",
    "BareGrid",
    "EnvCase",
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
