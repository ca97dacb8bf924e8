"""What a newcomer does first on a fresh clone works, and touches nothing tracked."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from sabench.report.manifest import check_folder, nested_reports

ROOT = Path(__file__).resolve().parents[1]


def test_make_report_may_write_every_committed_report_folder() -> None:
    """``make report`` rewrites reports/ and its nested reports; every file in them is one a
    manifest lists (the GIFs of reports/watch are the gallery's, under a manifest of its own),
    so none of the report commands refuses its folder."""
    reports = ROOT / "reports"
    assert check_folder(reports, subfolders=["paper_fig4", "trust", "frontier"])
    nested = {p.relative_to(reports).as_posix() for p in nested_reports(reports)}
    assert {"controllers", "team", "watch"} <= nested
    for name in nested:
        assert check_folder(reports / name)


@pytest.mark.slow
def test_make_report_on_a_fresh_clone_leaves_it_clean(tmp_path: Path) -> None:
    """A clone of the committed tree, ``make report`` in it (with this interpreter, whose
    packages stand in for the .venv it would install), then ``git status`` is clean."""
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
    venv = Path(sys.executable).parent.parent
    env = {**os.environ, "PYTHONPATH": str(clone)}  # the clone's sabench, not the checkout's
    done = subprocess.run(
        ["make", "-C", str(clone), "report", f"VENV={venv}", "-o", f"{venv}/.installed"],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    status = subprocess.run(
        ["git", "status", "--porcelain"], cwd=clone, capture_output=True, text=True, check=True
    ).stdout
    assert status == "", status
