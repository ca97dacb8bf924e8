"""What ``make report`` relies on to be fast: a progress line per source as it is done
and one per report, several reports in one run (``--then``), and the same files whether the
sources are compiled side by side in worker processes or one after the other here. No timing is
asserted (the project forbids it): the lines say where the time went, the files that it went
nowhere else."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from sabench.report import Report, compile_report, compile_reports, drawer
from sabench.report.__main__ import main
from tests.test_report_lead import _radius_sweep

#: ``report: <source>: 3 jobs, 18 episodes read in 0.4 s; tables 1.2 s; figures 0.9 s``.
PROGRESS = re.compile(
    r"^report: (?P<source>\S+): (?P<jobs>[\d,]+) jobs, (?P<episodes>[\d,]+) episodes read in "
    r"\d+\.\d s; tables \d+\.\d s; figures \d+\.\d s$"
)
#: ``report: <folder>: 2 sources in 3.1 s``.
TOTAL = re.compile(r"^report: (?P<out>\S+): (?P<n>\d+) sources? in \d+\.\d s$")


def _lines(err: str, pattern: re.Pattern[str]) -> list[re.Match[str]]:
    return [m for line in err.splitlines() if (m := pattern.match(line))]


def _files(folder: Path) -> dict[str, bytes]:
    """Every file a report wrote, by its path in the folder (the manifest, which records when
    and by whom, left out)."""
    return {
        p.relative_to(folder).as_posix(): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != "manifest.json"
    }


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("sweeps")
    return _radius_sweep(root / "a", radii=(0, 3), episodes=4), _radius_sweep(
        root / "b", radii=(1, 2, 3), episodes=3
    )


def test_a_progress_line_per_source_as_it_is_done_and_a_total(
    sweeps: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a, b = sweeps
    assert main([str(a), str(b), "--out", str(tmp_path / "rep"), "--boot", "50"]) == 0
    err = capsys.readouterr().err
    lines = _lines(err, PROGRESS)
    assert sorted(m["source"] for m in lines) == sorted([str(a), str(b)])
    counts = {m["source"]: (m["jobs"], m["episodes"]) for m in lines}
    assert counts[str(a)] == ("2", "8") and counts[str(b)] == ("3", "9")
    (total,) = _lines(err, TOTAL)
    assert total["out"] == str(tmp_path / "rep") and total["n"] == "2"
    # Each source's line comes before the report's.
    assert err.index(str(total[0])) > max(err.index(m[0]) for m in lines)


def test_several_reports_in_one_run_write_what_separate_runs_write(
    sweeps: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a, b = sweeps
    argv = [str(a), "--out", str(tmp_path / "one" / "a"), "--boot", "50", "--then", str(b)]
    argv += ["--out", str(tmp_path / "one" / "b"), "--boot", "50"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert sorted(m["source"] for m in _lines(err, PROGRESS)) == sorted([str(a), str(b)])
    assert sorted(m["out"] for m in _lines(err, TOTAL)) == sorted(
        [str(tmp_path / "one" / "a"), str(tmp_path / "one" / "b")]
    )
    for sweep, name in ((a, "a"), (b, "b")):
        assert main([str(sweep), "--out", str(tmp_path / "apart" / name), "--boot", "50"]) == 0
        assert _files(tmp_path / "one" / name) == _files(tmp_path / "apart" / name)


def test_a_report_nested_in_another_of_the_same_run_is_left_alone(
    sweeps: tuple[Path, Path], tmp_path: Path
) -> None:
    """As ``make report`` writes ``reports/`` and ``reports/awareness/`` in one run."""
    a, b = sweeps
    out = tmp_path / "reports"
    found = compile_reports([Report((a,), out, n_boot=50), Report((b,), out / "inner", n_boot=50)])
    assert [len(jobs) for jobs in found] == [2, 3]
    manifest = (out / "manifest.json").read_text()
    assert "inner/" not in manifest and (out / "inner" / "manifest.json").exists()
    # Again into the same folders: each report replaces its own files only.
    compile_reports([Report((a,), out, n_boot=50), Report((b,), out / "inner", n_boot=50)])
    assert (out / "inner" / "README.md").exists() and (out / "README.md").exists()


@pytest.mark.parametrize("several", [False, True])
def test_workers_write_the_same_files_as_one_process(
    sweeps: tuple[Path, Path], tmp_path: Path, several: bool
) -> None:
    """Side by side (several sources) or with the figures drawn beside the tables (one): the
    very bytes of one process, figures included."""
    a, b = sweeps
    sources = [a, b] if several else [a]
    compile_report(sources, tmp_path / "here", n_boot=50, workers=0)
    compile_report(sources, tmp_path / "workers", n_boot=50, workers=2)
    here, workers = _files(tmp_path / "here"), _files(tmp_path / "workers")
    assert any(name.endswith(".png") for name in here)
    assert here == workers


@drawer.background
def _broken_figure(*args: object, **kwargs: object) -> None:
    raise RuntimeError("a figure that cannot be drawn")


@pytest.mark.parametrize("several", [False, True])
def test_an_error_in_a_worker_leaves_the_report_folder_as_it_was(
    sweeps: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, several: bool
) -> None:
    from sabench.report import sweep

    a, b = sweeps
    sources = [a, b] if several else [a]
    out = tmp_path / "rep"
    compile_report(sources, out, n_boot=50)
    before = _files(out)
    monkeypatch.setattr(sweep, "figure", _broken_figure)
    with pytest.raises(RuntimeError, match="cannot be drawn"):
        compile_report(sources, out, n_boot=50, workers=2)
    assert _files(out) == before
