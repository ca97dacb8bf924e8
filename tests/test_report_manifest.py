"""The report writes only where asked, lists what it wrote, and overwrites nothing else."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from sabench.errors import ResultsError
from sabench.report import compile_report
from sabench.report.__main__ import latest_run, main
from sabench.report.manifest import MANIFEST, ReportFolderError
from tests.helpers import run_tiny


def _files(folder: Path) -> dict[str, bytes]:
    return {
        p.relative_to(folder).as_posix(): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _listed(folder: Path) -> list[str]:
    return json.loads((folder / MANIFEST).read_text())["files"]


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two tiny sweeps (``a``: radius 0 and 2; ``b``: one job), made once for the module."""
    root = tmp_path_factory.mktemp("sweeps")
    run_tiny(root / "a" / "radius=0", radius=0)
    run_tiny(root / "a" / "radius=2", radius=2)
    run_tiny(root / "b" / "radius=1", radius=1)
    return root


def test_the_manifest_lists_every_file_the_report_wrote(sweeps: Path, tmp_path: Path) -> None:
    out = tmp_path / "rep"
    compile_report([sweeps / "a", sweeps / "b"], out, n_boot=50)
    written = sorted(set(_files(out)) - {MANIFEST})
    assert _listed(out) == written
    assert "a/summary.csv" in written and "b/summary.md" in written  # the sources' sub-folders
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]  # no staging left


def test_out_refuses_a_folder_of_other_files_before_writing(
    sweeps: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "project"
    out.mkdir()
    for name in ("README.md", "a.txt", "b.txt", "c.txt", "d.txt"):
        (out / name).write_text("the user's own\n")
    before = _files(out)
    assert main([str(sweeps / "a"), "--out", str(out), "--boot", "50"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "5 file(s) and no manifest.json (README.md, a.txt, b.txt and 2 more)" in err[0]
    assert "--force" in err[0]
    assert _files(out) == before  # nothing written, nothing removed


def test_force_writes_but_deletes_nothing_it_did_not_write(
    sweeps: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "project"
    out.mkdir()
    (out / "notes.txt").write_text("mine\n")
    assert main([str(sweeps / "a"), "--out", str(out), "--force", "--boot", "50"]) == 0
    assert "kept 1 file(s)" in capsys.readouterr().err
    assert (out / "notes.txt").read_text() == "mine\n"
    assert "notes.txt" not in _listed(out) and "README.md" in _listed(out)
    # Still not the report's: the next report there is refused again without --force.
    with pytest.raises(ReportFolderError, match=r"1 file\(s\) that its manifest.json does not"):
        compile_report(sweeps / "a", out, n_boot=50)
    assert (out / "notes.txt").read_text() == "mine\n"


def test_an_empty_or_new_folder_and_an_earlier_report_are_fine(
    sweeps: Path, tmp_path: Path
) -> None:
    (tmp_path / "empty").mkdir()
    compile_report(sweeps / "a", tmp_path / "empty", n_boot=50)
    compile_report(sweeps / "a", tmp_path / "new" / "deeper", n_boot=50)
    # Of several sources, then of one: the old sub-folders' files go, and so do the folders.
    out = tmp_path / "rep"
    compile_report([sweeps / "a", sweeps / "b"], out, n_boot=50)
    compile_report(sweeps / "b", out, n_boot=50)
    assert not (out / "a").exists() and not (out / "b").exists()
    assert sorted(set(_files(out)) - {MANIFEST}) == _listed(out)


def test_nested_reports_leave_each_other_alone(sweeps: Path, tmp_path: Path) -> None:
    out = tmp_path / "reports"
    compile_report([sweeps / "a", sweeps / "b"], out, n_boot=50)
    compile_report(sweeps / "b", out / "controllers", n_boot=50)
    inner = _files(out / "controllers")
    assert not [f for f in _listed(out) if f.startswith("controllers/")]
    # The outer report again (of one source now, so its sub-folders a/ and b/ go): the nested
    # report is neither foreign to it nor stale.
    compile_report(sweeps / "a", out, n_boot=50)
    assert _files(out / "controllers") == inner
    assert not (out / "a").exists()
    compile_report(sweeps / "b", out / "controllers", n_boot=50)
    assert (out / "README.md").exists()
    # A report of several sources whose sub-folder is another report is refused.
    compile_report(sweeps / "b", out / "a", n_boot=50)
    with pytest.raises(ReportFolderError, match="holds another report"):
        compile_report([sweeps / "a", sweeps / "b"], out, n_boot=50)


def test_a_report_forced_into_a_sub_folder_is_not_stale(sweeps: Path, tmp_path: Path) -> None:
    out = tmp_path / "reports"
    compile_report([sweeps / "a", sweeps / "b"], out, n_boot=50)
    # The outer report's sub-folder b/ taken over by a report of its own.
    compile_report(sweeps / "a", out / "b", n_boot=50, force=True)
    inner = _files(out / "b")
    compile_report(sweeps / "a", out, n_boot=50)  # the outer manifest's b/ files are stale now
    assert not (out / "a").exists()
    assert _files(out / "b") == inner


def test_a_report_that_fails_changes_nothing(sweeps: Path, tmp_path: Path) -> None:
    out = tmp_path / "rep"
    compile_report(sweeps / "a", out, n_boot=50)
    before = _files(out)
    bad = tmp_path / "bad"
    run_tiny(bad / "x")
    shutil.copytree(bad / "x", bad / "copy")  # duplicate episodes: refused half-way
    with pytest.raises(ResultsError, match="duplicate episodes"):
        compile_report(bad, out, n_boot=50)
    assert _files(out) == before
    with pytest.raises(ResultsError, match="duplicate episodes"):
        compile_report(bad, tmp_path / "never", n_boot=50)
    assert not (tmp_path / "never").exists()


def test_a_bare_report_goes_into_the_sweep_folder(
    sweeps: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    sweep = tmp_path / "outputs" / "multirun" / "radius=0,2"
    shutil.copytree(sweeps / "a", sweep)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "reports").mkdir()
    (tmp_path / "reports" / "README.md").write_text("committed\n")
    assert main(["--boot", "50"]) == 0
    printed = capsys.readouterr().out
    assert f"wrote {Path('outputs/multirun/radius=0,2/report/README.md')}" in printed
    assert MANIFEST in {p.name for p in (sweep / "report").iterdir()}
    assert (tmp_path / "reports" / "README.md").read_text() == "committed\n"
    # The report inside the sweep is no job of it: reporting it again finds the same jobs.
    assert main([str(sweep), "--boot", "50"]) == 0
    assert "(2 jobs)" in capsys.readouterr().out
    # Several PATHs need --out: refused, nothing written.
    assert main([str(sweeps / "a"), str(sweeps / "b")]) == 2
    assert "add --out DIR" in capsys.readouterr().err
    assert not (sweeps / "a" / "report").exists()


def test_the_newest_run_is_not_the_one_last_reported(tmp_path: Path) -> None:
    old, new = (tmp_path / "multirun" / name for name in ("old", "new"))
    for folder, when in ((old, 1_000_000), (new, 2_000_000)):
        (folder / "radius=0").mkdir(parents=True)
        for marker in (folder / "multirun.yaml", folder / "radius=0" / "status.json"):
            marker.write_text("{}")
            os.utime(marker, (when, when))
    (old / "report").mkdir()  # a report written into the old sweep touches its folder
    assert latest_run(tmp_path) == new


def test_a_manifest_the_report_did_not_write_protects_nothing_it_lists(
    sweeps: Path, tmp_path: Path
) -> None:
    """A user's manifest.json is a file like any other, and no entry reaches out of the folder."""
    data = tmp_path / "data"
    data.mkdir()
    (data / "a.csv").write_text("1\n")
    (data / MANIFEST).write_text(json.dumps({"name": "my dataset", "files": ["a.csv"]}))
    before = _files(data)
    assert main([str(sweeps / "a"), "--out", str(data), "--boot", "50"]) == 2
    assert _files(data) == before
    # A report manifest whose entries leave the folder is refused, and the file outside stays.
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me\n")
    evil = tmp_path / "evil"
    evil.mkdir()
    entry = {"written_by": "python -m sabench.report", "files": ["../victim.txt"]}
    (evil / MANIFEST).write_text(json.dumps(entry))
    assert main([str(sweeps / "a"), "--out", str(evil), "--boot", "50"]) == 2
    assert victim.read_text() == "keep me\n"
    # Forced, the report writes, and deletes nothing its own manifests did not list.
    assert main([str(sweeps / "a"), "--out", str(data), "--boot", "50", "--force"]) == 0
    assert (data / "a.csv").read_text() == "1\n"


def test_a_publish_cut_short_leaves_a_folder_the_next_report_rewrites(
    sweeps: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "rep"
    compile_report([sweeps / "b"], out, n_boot=50)
    real = os.replace
    moved = []

    def failing(src: object, dst: object) -> None:
        if ".sabench-report-" not in str(dst):  # a move into place, not a write while compiling
            moved.append(dst)
            if len(moved) == 3:
                raise OSError(28, "No space left on device")
        real(src, dst)  # type: ignore[arg-type]

    monkeypatch.setattr(os, "replace", failing)
    with pytest.raises(OSError):
        compile_report([sweeps / "a"], out, n_boot=50)
    monkeypatch.setattr(os, "replace", real)
    # Every file there is listed by a manifest: the same report goes through without --force.
    assert main([str(sweeps / "a"), "--out", str(out), "--boot", "50"]) == 0
    assert sorted(set(_files(out)) - {MANIFEST}) == _listed(out)


def test_the_newest_run_is_found_wherever_the_sweep_dir_put_it(tmp_path: Path) -> None:
    """A sweep given ``hydra.sweep.dir=outputs/A`` (or a single run's ``hydra.run.dir``) counts
    as much as one in ``outputs/multirun/``; a report or a model folder is no run."""
    named = [
        (tmp_path / "multirun" / "radius=0,3", 1_000_000, "sweep"),
        (tmp_path / "A", 2_000_000, "sweep"),
        (tmp_path / "mine" / "single", 3_000_000, "run"),
    ]
    for folder, when, kind in named:
        job = folder / "radius=0" if kind == "sweep" else folder
        job.mkdir(parents=True)
        markers = [job / "status.json"] + ([folder / "multirun.yaml"] if kind == "sweep" else [])
        for marker in markers:
            marker.write_text("{}")
            os.utime(marker, (when, when))
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "gru-1.json").write_text("{}")
    assert latest_run(tmp_path) == tmp_path / "mine" / "single"
    os.utime(tmp_path / "A" / "multirun.yaml", (4_000_000, 4_000_000))
    assert latest_run(tmp_path) == tmp_path / "A"  # not its job folder: the sweep
