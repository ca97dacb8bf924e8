"""``objective``: the one number a job returns, for Hydra's sweepers to minimise.

``objective=collisions_agent`` returns the mean of that column of the job's ``episodes.csv``;
``objective=collisions_agent+0.01*steps`` a weighted sum of such means. The expression may use
numbers, the outcome columns below, ``+ - * /``, unary minus and parentheses, nothing else (it
is parsed, never evaluated as Python). The job returns None without one.
"""

from __future__ import annotations

import ast
import math
from typing import TYPE_CHECKING

from sabench.errors import ConfigError

if TYPE_CHECKING:
    import pandas as pd  # evaluate's argument; the config check (parse) needs no pandas

#: The columns of episodes.csv an objective may name (its outcomes and costs, per episode).
COLUMNS: tuple[str, ...] = (
    "success",
    "steps",
    "detour",
    "collisions",
    "collisions_agent",
    "collisions_obstacle",
    "collisions_wall",
    "route_changes",
    "steps_observed",
    "steps_estimating",
    "steps_shortest",
    "sensing_cells",
    "sensing_window_cells",
    "sensing_los_cells",
    "sensing_blind_steps",
    "sensing_reach_mean",
    "estimator_calls",
    "estimate_checks",
    "estimate_hits",
    "decision_mem_kb",
    "decision_cpu_s",
    "decision_controller_cpu_s",
    "decision_estimator_cpu_s",
    "decision_cpu_us_per_step",
    "rss_peak_mb",
)

_ALLOWED = (ast.BinOp, ast.UnaryOp, ast.Load, ast.Add, ast.Sub, ast.Mult, ast.Div, ast.USub)


def parse(expression: str) -> ast.expr:
    """The checked expression tree.

    Raises:
        ConfigError: naming ``objective``, the expression and what is allowed.
    """
    try:
        tree = ast.parse(expression, mode="eval").body
    except SyntaxError:
        raise ConfigError(
            f"'objective' {expression!r} is not an expression of columns and numbers "
            "(e.g. collisions_agent+0.01*steps)"
        ) from None
    for node in ast.walk(tree):
        if isinstance(node, ast.Name):
            if node.id not in COLUMNS:
                raise ConfigError(
                    f"'objective' {expression!r}: unknown column {node.id!r} (one of "
                    f"{', '.join(COLUMNS)})"
                )
        elif isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, int | float):
                raise ConfigError(f"'objective' {expression!r}: only numbers and columns")
        elif not isinstance(node, _ALLOWED):
            raise ConfigError(
                f"'objective' {expression!r}: only + - * / and parentheses combine columns "
                f"(got {type(node).__name__})"
            )
    return tree


def _value(node: ast.expr, means: dict[str, float]) -> float:
    if isinstance(node, ast.Name):
        return means[node.id]
    if isinstance(node, ast.Constant):
        return float(node.value)
    if isinstance(node, ast.UnaryOp):
        return -_value(node.operand, means)
    assert isinstance(node, ast.BinOp)
    a, b = _value(node.left, means), _value(node.right, means)
    if isinstance(node.op, ast.Add):
        return a + b
    if isinstance(node.op, ast.Sub):
        return a - b
    if isinstance(node.op, ast.Mult):
        return a * b
    return a / b if b != 0 else math.inf


def evaluate(expression: str, episodes: pd.DataFrame) -> float:
    """The objective of a job: its columns' means over the episodes, combined.

    A column with no value (``detour`` when no episode succeeded) reads as NaN.
    """
    import pandas as pd

    tree = parse(expression)
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    means = {name: float(pd.to_numeric(episodes[name]).mean()) for name in names}
    return _value(tree, means)
