"""``sabench.compare``: which rows of two result tables differ, and columns left out on request."""

from __future__ import annotations

import pandas as pd

from sabench.compare import _differ


def table(**changes: list[object]) -> pd.DataFrame:
    base: dict[str, list[object]] = {
        "episode": [0, 1, 2, 3, 4],
        "steps": [10, 11, 12, 13, 14],
        "decision_mem_kb": [1.0, 1.0, 1.0, 1.0, 1.0],
    }
    return pd.DataFrame({**base, **changes})


def test_the_differing_episodes_are_counted_and_named() -> None:
    why = _differ(table(), table(steps=[10, 99, 12, 98, 14]))
    assert "2 of 5 rows differ (episodes 1, 3) in steps" in why
    assert "column steps differs first in row 1: 11 (baseline) vs 99 (new)" in why
    assert _differ(table(), table()) == ""


def test_every_differing_column_is_listed() -> None:
    why = _differ(table(), table(steps=[10, 99, 12, 13, 14], decision_mem_kb=[2.0] * 5))
    assert "5 of 5 rows differ" in why and "in steps, decision_mem_kb" in why
    # Left out (what --ignore does before comparing), only the outcome column counts.
    a, b = table().drop(columns="decision_mem_kb"), table(decision_mem_kb=[2.0] * 5)
    assert _differ(a, b.drop(columns="decision_mem_kb")) == ""
