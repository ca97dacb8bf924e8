"""How the report's tables write numbers: plain decimals, and times in a unit that reads."""

from __future__ import annotations

import re
from pathlib import Path

import pandas as pd
import pytest

from sabench.report import compile_report
from sabench.report.aggregate import METRICS
from sabench.report.render import _num, paired_markdown, results_markdown, time_unit
from tests.helpers import run_tiny

#: A number in scientific notation (``6.6e-05``, ``1.07e+03``).
SCIENTIFIC = re.compile(r"\d(\.\d+)?e[-+]\d")


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (6.6e-05, "0.000066"),
        (4.63e-05, "0.0000463"),
        (1070.4, "1070"),
        (12345.6, "12346"),
        (10.25, "10.2"),
        (0.066, "0.066"),
        (1.0, "1"),
        (323.0, "323"),
        (-0.00025, "-0.00025"),
        (0.0, "0"),
        (-1e-9, "-0.000000001"),
        (float("nan"), "–"),
        (None, "–"),
        (7, "7"),
    ],
)
def test_a_number_is_written_in_plain_decimals(value: object, text: str) -> None:
    assert _num(value) == text
    assert not SCIENTIFIC.search(_num(value))


def test_a_sign_is_written_on_request() -> None:
    signed = [_num(x, sign=True) for x in (2.5, -2.5, 0.0)]
    assert signed == ["+2.5", "-2.5", "0"]


def test_a_time_is_shown_in_the_unit_that_reads() -> None:
    assert time_unit([0.0, 5.46e-05, 0.000164], 1.0) == ("µs", pytest.approx(1e6))
    assert time_unit([0.002, 0.004], 1.0) == ("ms", pytest.approx(1e3))
    assert time_unit([2.5, 40.0], 1.0) == ("s", 1.0)
    assert time_unit([28.0, 127.0], 1e-6) == ("µs", 1.0)
    assert time_unit([1200.0, 3000.0], 1e-6) == ("ms", pytest.approx(1e-3))
    assert time_unit([], 1.0) == ("s", 1.0)


def test_every_time_metric_can_change_its_unit() -> None:
    times = [m for m in METRICS if m.seconds]
    assert {m.column for m in times} >= {"decision_controller_cpu_s", "decision_estimator_cpu_s"}
    for metric in times:
        assert "(ms/" in metric.relabel("ms")


def test_the_results_table_shows_seconds_per_episode_in_microseconds() -> None:
    row = {"controller": "game", "estimator": "gru", "size": 15, "radius": 3, "episodes": 100}
    row["status"] = "ok"
    for column, mean in (("decision_estimator_cpu_s", 6.6e-05), ("decision_mem_kb", 1070.4)):
        row |= {f"{column}_mean": mean, f"{column}_lo": 0.7 * mean, f"{column}_hi": 1.3 * mean}
    text = results_markdown(pd.DataFrame([row]))
    assert "estimator CPU (µs/episode)" in text and "(s/episode)" not in text
    assert "| 66 [46.2, 85.8] | 1070 [749, 1392] |" in text
    assert not SCIENTIFIC.search(text)


def test_the_paired_controllers_table_has_no_scientific_notation() -> None:
    pairs = pd.DataFrame(
        [
            {
                "controller": "game",
                "versus": "dijkstra",
                "size": 15,
                "pairs": 500,
                "steps_diff": 0.00004,
                "steps_diff_lo": -0.00002,
                "steps_diff_hi": 0.0001,
                "decision_cpu_us_per_step_diff": 2400.0,
                "decision_cpu_us_per_step_diff_lo": 2100.0,
                "decision_cpu_us_per_step_diff_hi": 2700.0,
            }
        ]
    )
    text = paired_markdown(pairs)
    assert "Δ decision CPU ms/step" in text and "| 2.4 [2.1, 2.7] |" in text
    assert "0.00004 [-0.00002, 0.0001]" in text and not SCIENTIFIC.search(text)


def test_no_table_of_a_report_writes_scientific_notation(tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    for radius in (0, 3):
        run_tiny(sweep / f"radius={radius}", radius=radius, episodes=4)
    compile_report(sweep, tmp_path / "rep", n_boot=50)
    for page in ("README.md", "summary.md"):
        text = (tmp_path / "rep" / page).read_text()
        assert not SCIENTIFIC.search(text), SCIENTIFIC.search(text)
    assert "controller CPU (µs/episode)" in (tmp_path / "rep" / "README.md").read_text()
    # A zero-width interval from a handful of episodes is said to be one.
    for page in ("README.md", "summary.md"):
        assert "the rule of three" in (tmp_path / "rep" / page).read_text()
