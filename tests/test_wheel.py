"""Installed as a wheel, sabench runs from any folder (slow: builds and installs the wheel)."""

from __future__ import annotations

import json
import shutil
import site
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(args, cwd=cwd, capture_output=True, text=True, check=False)


@pytest.mark.slow
def test_the_wheel_runs_a_sweep_and_a_report_outside_the_checkout(tmp_path: Path) -> None:
    # Built from a copy, so that the build's folders never land in the checkout; the copy keeps
    # .git, so the build records the checkout's commit and dirty flag.
    source = tmp_path / "source"
    skip = shutil.ignore_patterns(
        ".venv", "outputs", "build", "*.egg-info", "__pycache__", ".*_cache", "reports"
    )
    shutil.copytree(ROOT, source, ignore=skip)
    head = _run(["git", "rev-parse", "HEAD"], ROOT).stdout.strip()
    dirty = bool(
        [
            line
            for line in _run(
                ["git", "status", "--porcelain", "--untracked-files=no"], source
            ).stdout.splitlines()
            if not line[3:].startswith(("reports/", "baselines/"))
            or line[3:].startswith("baselines/models/")
        ]
    )
    wheels = tmp_path / "wheels"
    built = _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(wheels),
            str(source),
        ],
        cwd=tmp_path,
    )
    assert built.returncode == 0, built.stderr[-2000:]
    wheel = next(wheels.glob("sabench-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    assert "sabench/conf/config.yaml" in names and "sabench/conf/sensing/diamond.yaml" in names
    assert any(n.startswith("sabench/models/gru-") and n.endswith(".pt") for n in names)
    assert "sabench/_build_info.json" in names
    # A fresh virtualenv with the wheel alone, inside a repository of someone else's (whose
    # commit must never be recorded); its dependencies come from this one's site-packages
    # through a .pth file (the checkout's editable install is not on that path).
    foreign = tmp_path / "project"
    foreign.mkdir()
    for args in (["init", "-q"], ["commit", "-q", "--allow-empty", "-m", "theirs"]):
        _run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], foreign)
    theirs = _run(["git", "rev-parse", "HEAD"], foreign).stdout.strip()
    assert theirs and theirs != head
    env_dir = foreign / "venv"
    venv.create(env_dir, with_pip=True)
    python = env_dir / "bin" / "python"
    done = _run([str(python), "-m", "pip", "install", "-q", "--no-deps", str(wheel)], tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    own_site = _run([str(python), "-c", "import site; print(site.getsitepackages()[0])"], tmp_path)
    Path(own_site.stdout.strip(), "zz_deps.pth").write_text(site.getsitepackages()[0] + "\n")
    elsewhere = foreign / "elsewhere"
    elsewhere.mkdir()
    where = _run([str(python), "-c", "import sabench; print(sabench.__file__)"], elsewhere)
    assert str(env_dir) in where.stdout, where.stdout + where.stderr
    sweep = _run(
        [
            str(python),
            "-m",
            "sabench.run",
            "-m",
            "radius=0,3",
            "size=8",
            "episodes=5",
            "progress=false",
        ],
        elsewhere,
    )
    assert sweep.returncode == 0, sweep.stderr[-2000:]
    report = _run([str(python), "-m", "sabench.report"], elsewhere)
    assert report.returncode == 0, report.stderr[-2000:]
    jobs = list((elsewhere / "outputs" / "multirun").glob("*/*/episodes.csv"))
    assert len(jobs) == 2
    assert list((elsewhere / "outputs" / "multirun").glob("*/report/README.md"))
    assert not (elsewhere / "outputs" / "models").exists()  # the packaged GRU was found
    meta = json.loads(jobs[0].with_name("metadata.json").read_text())
    assert meta["git"] == {"commit": head, "dirty": dirty, "version": "0.1.0", "source": "wheel"}
