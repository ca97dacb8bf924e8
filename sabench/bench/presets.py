"""The preset and training sections: the real commands, timed from outside."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sabench.report.render import markdown_table

#: Presets timed end to end by the ``presets`` section, in this order.
PRESETS: tuple[str, ...] = ("paper_fig5", "paper_fig4", "paper_fig6")
#: Every model the presets need: (what, command-line arguments of ``python -m sabench.train``).
TRAININGS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("GRU estimator", ("estimator=gru",)),
    ("DQN, radius 0..7", ("controller=dqn", "-m", "radius=0,1,2,3,4,5,6,7")),
)


def bench_preset(preset: str, folder: Path, launcher: str = "joblib") -> dict[str, float]:
    """Run a preset end to end in a fresh folder; wall time and what the jobs did."""
    sweep = folder / preset
    cmd = [
        sys.executable,
        "-m",
        "sabench.run",
        f"experiment={preset}",
        f"hydra/launcher={launcher}",
        "progress=false",
        f"hydra.sweep.dir={sweep}",
    ]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{done.stderr[-2000:]}")
    jobs = [json.loads(m.read_text()) for m in sweep.glob("*/metadata.json")]
    figures = [j.get("job", {}) for j in jobs]
    return {
        "wall_s": wall,
        "jobs": len(jobs),
        # Navigation jobs count episodes; horizon-study jobs count held-out trajectories.
        "episodes": sum(
            int(j.get("episodes") or j["config"]["horizon_study"]["episodes"]) for j in jobs
        ),
        "steps": sum(int(f.get("steps", 0)) for f in figures),
        "job_wall_s": sum(float(f.get("wall_s", 0.0)) for f in figures),
        "decision_cpu_s": sum(float(f.get("decision_cpu_s", 0.0)) for f in figures),
    }


def bench_training(args: tuple[str, ...], folder: Path) -> float:
    """Wall seconds of one ``python -m sabench.train`` command into a fresh model folder."""
    cmd = [sys.executable, "-m", "sabench.train", *args, "--out", str(folder), "--force"]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{done.stderr[-2000:]}")
    return time.perf_counter() - t0


def presets_section() -> None:
    print("## Paper presets end to end (models trained already; one job per core, joblib)\n")
    rows = []
    with tempfile.TemporaryDirectory(prefix="sabench-bench-") as tmp:
        for preset in PRESETS:
            m = bench_preset(preset, Path(tmp))
            rows.append(
                [
                    preset,
                    m["jobs"],
                    f"{m['episodes']:,}",
                    f"{m['steps']:,}",
                    f"{m['wall_s']:.1f}",
                    f"{m['job_wall_s']:.1f}",
                    f"{m['decision_cpu_s']:.1f}",
                    f"{m['wall_s'] / 60:.2f}",
                ]
            )
    print(
        markdown_table(
            [
                "preset",
                "jobs",
                "episodes (trajectories)",
                "steps",
                "wall s (whole command)",
                "sum of jobs' own wall s",
                "o-agent decision CPU s",
                "minutes",
            ],
            rows,
        )
    )
    print(
        "The whole command includes Python and torch start-up, the preflight of every "
        "job, Hydra composing each job's config and the workers' start.\n"
    )


def train_section() -> None:
    print("## Training every model the presets need (from scratch, into a fresh folder)\n")
    rows = []
    total = 0.0
    with tempfile.TemporaryDirectory(prefix="sabench-train-") as tmp:
        for what, args in TRAININGS:
            wall = bench_training(args, Path(tmp))
            total += wall
            rows.append([what, f"python -m sabench.train {' '.join(args)}", f"{wall:.1f}"])
    rows.append(["all", "", f"{total:.1f} ({total / 60:.1f} min)"])
    print(markdown_table(["model", "command", "wall s"], rows))
    print("Each model is trained from scratch, one after another, with one torch thread.\n")
