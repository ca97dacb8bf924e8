"""Provenance: a result records the commit of the code that made it, and only that one."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

import sabench.provenance as provenance
from sabench import __version__
from sabench._build import build_info
from sabench._git import checkout_commit

ROOT = Path(__file__).resolve().parents[1]


def _git(cwd: Path, *args: str) -> str:
    return subprocess.run(
        ["git", *args], cwd=cwd, capture_output=True, text=True, check=True
    ).stdout.strip()


def _repo(folder: Path) -> str:
    """A git repository with one commit at ``folder``; returns the commit."""
    folder.mkdir(parents=True, exist_ok=True)
    _git(folder, "init", "-q")
    (folder / "file.txt").write_text("x\n")
    _git(folder, "add", "file.txt")
    _git(folder, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "one")
    return _git(folder, "rev-parse", "HEAD")


def test_a_run_from_the_checkout_records_its_head() -> None:
    info = provenance.git_info()
    assert info["commit"] == _git(ROOT, "rev-parse", "HEAD")
    assert info["source"] == "checkout" and info["version"] == __version__
    assert isinstance(info["dirty"], bool)


def test_a_repository_that_merely_encloses_the_package_is_not_asked(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An installed sabench inside some other repository (a venv in a project's folder) records
    the commit its wheel was built from, never that repository's."""
    foreign = _repo(tmp_path / "project")
    package = tmp_path / "project" / "venv" / "lib" / "site-packages" / "sabench"
    package.mkdir(parents=True)
    monkeypatch.setattr(provenance, "_PACKAGE", package)
    assert checkout_commit(package.parent) is None  # not the top of its work tree
    info = provenance.git_info()
    assert info == {"commit": None, "dirty": None, "version": __version__, "source": "unknown"}
    built = {"version": "9.9.9", "commit": "a" * 40, "dirty": False}
    (package / provenance.BUILD_INFO).write_text(json.dumps(built))
    info = provenance.git_info()
    assert info == {**built, "source": "wheel"}
    assert info["commit"] != foreign


def test_the_build_hook_records_the_commit_it_builds_from() -> None:
    info = build_info("1.2.3")
    assert info["version"] == "1.2.3"
    assert info["commit"] == _git(ROOT, "rev-parse", "HEAD")
    assert isinstance(info["dirty"], bool)


def test_dirty_means_code_not_results(tmp_path: Path) -> None:
    co = tmp_path / "co"
    _repo(co)
    for rel in ("reports/README.md", "baselines/x/metadata.json", "baselines/models/m.json"):
        (co / rel).parent.mkdir(parents=True, exist_ok=True)
        (co / rel).write_text("a\n")
    _git(co, "add", ".")
    _git(co, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "two")
    commit = _git(co, "rev-parse", "HEAD")
    (co / "untracked.py").write_text("new\n")
    (co / "reports/README.md").write_text("b\n")
    (co / "baselines/x/metadata.json").write_text("b\n")
    assert checkout_commit(co) == {"commit": commit, "dirty": False}
    (co / "baselines/models/m.json").write_text("b\n")  # weights change results
    assert checkout_commit(co) == {"commit": commit, "dirty": True}


def test_the_committed_baselines_record_their_commit() -> None:
    """Every committed job folder and model sidecar says which commit made it."""
    missing = [
        str(meta.parent.relative_to(ROOT))
        for meta in sorted((ROOT / "baselines").rglob("metadata.json"))
        if not (json.loads(meta.read_text()).get("git") or {}).get("commit")
    ]
    sidecars = [
        p
        for p in sorted((ROOT / "baselines" / "models").glob("*.json"))
        if not (json.loads(p.read_text()).get("code", {}).get("git") or {}).get("commit")
    ]
    assert not missing, f"{len(missing)} job folders without a commit, e.g. {missing[:3]}"
    assert not sidecars, f"model sidecars without a commit: {[p.name for p in sidecars]}"
