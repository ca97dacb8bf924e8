"""The POGEMA comparison's table: alternating workers, its CSV, its ratios (no speed asserted)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from sabench.bench.pogema import (
    COLUMNS,
    LOOP,
    Contender,
    PogemaBench,
    run,
    summarise,
    table_header,
    write,
)
from sabench.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
POGEMA_PYTHON = ROOT / ".venv-pogema" / "bin" / "python"


def test_two_workers_alternate_and_the_csv_has_a_row_per_round_m_and_env(tmp_path: Path) -> None:
    bench = PogemaBench(
        size=10, radius=2, density=0.1, n_xagents=2, ms=(1, 3), rounds=2, seconds=0.15
    )
    # Both columns are sabench here (CI has no POGEMA venv): the alternation and the table are
    # what is tested.
    contenders = (
        Contender("a", sys.executable, "sabench"),
        Contender("b", sys.executable, "sabench"),
    )
    rows, versions = run(bench, contenders)
    assert [(r["round"], r["m"]) for r in rows[::2]] == [(r, m) for r in range(2) for m in (1, 3)]
    # Who goes first swaps from round to round.
    assert [r["env"] for r in rows[:4]] == ["a", "b", "a", "b"]
    assert [r["env"] for r in rows[4:8]] == ["b", "a", "b", "a"]
    for r in rows:
        assert r["steps"] > 0 and r["resets"] > 0  # 40-step episodes in 0.15 s: resets inside
        assert r["steps_s"] == r["steps"] / r["seconds"]
        assert r["between_resets_s"] > r["steps_s"]
        assert r["reset_ms"] == 1e3 * r["reset_seconds"] / r["resets"]
    assert set(versions) == {"a", "b"} and "sabench" in versions["a"]
    out = tmp_path / "bench" / "pogema.csv"
    side = write(rows, versions, bench, out, ["python", "-m", "sabench.bench.pogema"])
    with out.open() as f:
        read = list(csv.DictReader(f))
    assert tuple(read[0]) == COLUMNS and len(read) == 2 * 2 * 2
    record = json.loads(side.read_text())
    assert record["bench"]["ms"] == [1, 3] and record["versions"] == versions
    table = summarise(rows, "a", "b")
    assert [t[0] for t in table] == ["1", "3"]
    assert all(len(t) == len(table_header("a", "b")) for t in table)


def test_the_ratio_is_the_median_of_the_ratios_within_rounds() -> None:
    def row(r: int, env: str, steps_s: float, between: float, reset_ms: float) -> dict[str, object]:
        return {
            "round": r,
            "m": 8,
            "env": env,
            "steps_s": steps_s,
            "between_resets_s": between,
            "reset_ms": reset_ms,
        }

    rows = [
        row(0, "a", 300.0, 400.0, 1.0),
        row(0, "b", 100.0, 200.0, 10.0),
        row(1, "a", 200.0, 300.0, 2.0),
        row(1, "b", 200.0, 300.0, 20.0),
        row(2, "a", 900.0, 800.0, 3.0),
        row(2, "b", 450.0, 400.0, 30.0),
    ]
    (line,) = summarise(rows, "a", "b")
    # Within rounds: 3, 1, 2 (a ratio of medians would be 300 / 200 = 1.5).
    assert line[3] == "2.00 (1.00-3.00)"
    assert line[6] == "2.00 (1.00-2.00)"
    assert line[1] == "300 (200-900)" and line[7] == "2.0 (1.0-3.0)"


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ConfigError, match="'ms'"):
        PogemaBench(ms=(0,)).validate()
    with pytest.raises(ConfigError, match="'radius'"):
        PogemaBench(radius=0).validate()
    with pytest.raises(ConfigError, match="'seconds'"):
        PogemaBench(seconds=0).validate()


@pytest.mark.skipif(not POGEMA_PYTHON.exists(), reason="no .venv-pogema (make bench-pogema)")
def test_the_pogema_worker_answers_without_sabench(tmp_path: Path) -> None:
    # POGEMA's venv has no sabench (away from the checkout): the worker runs on numpy and pogema.
    assert subprocess.run(
        [str(POGEMA_PYTHON), "-c", "import sabench"], capture_output=True, check=False, cwd=tmp_path
    ).returncode
    done = subprocess.run(
        [str(POGEMA_PYTHON), str(LOOP), "pogema", "--size=10", "--radius=2", "--density=0.1"],
        input='{"m": 3, "seconds": 0.2}\n',
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
        cwd=tmp_path,
    )
    ready, answer = (json.loads(line) for line in done.stdout.splitlines())
    assert ready["versions"]["pogema"] == "1.4.0"
    assert answer["steps"] > 0 and answer["resets"] > 0


def test_the_worker_script_needs_no_sabench_import_to_start() -> None:
    # The script imports sabench only for the sabench env (POGEMA's venv has none).
    text = LOOP.read_text()
    head = text[: text.index("class _Sabench")]
    assert "import sabench" not in head and "from sabench" not in head
