"""``python -m sabench.bench`` (the package docstring says what it measures)."""

from __future__ import annotations

import argparse

import sabench.bench
from sabench.bench.cli import bench_cli
from sabench.bench.deciders import (
    GOAL_CASES,
    bench_controllers,
    bench_dqn_inference,
    bench_estimators,
    bench_goal,
)
from sabench.bench.env import (
    ENV_CASES,
    EnvCase,
    bench_env,
    bench_fields,
    bench_runner,
    bench_runner_parts,
)
from sabench.bench.presets import presets_section, train_section
from sabench.bench.team import bench_parallel
from sabench.report.render import markdown_table
from sabench.text import plain

SECTIONS: tuple[str, ...] = ("micro", "presets", "train")


bench_doc = sabench.bench.__doc__


def main(argv: list[str] | None = None) -> None:
    """Print the tables."""
    parser = argparse.ArgumentParser(
        prog="python -m sabench.bench",
        description=plain(bench_doc),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--quick", action="store_true", help="0.5 s per micro row instead of 3 s")
    parser.add_argument(
        "--sections",
        default=",".join(SECTIONS),
        help=f"comma-separated, of {', '.join(SECTIONS)} (default: all)",
    )
    args = parser.parse_args(argv)
    sections = [x.strip() for x in args.sections.split(",") if x.strip()]
    unknown = sorted(set(sections) - set(SECTIONS))
    if unknown:
        parser.error(f"--sections: unknown {unknown}; choose from {list(SECTIONS)}")
    if "micro" in sections:
        _cli(3 if args.quick else 5)
        _micro(0.5 if args.quick else 3.0)
    if "presets" in sections:
        presets_section()
    if "train" in sections:
        train_section()


def _cli(runs: int) -> None:
    """The command-line table: wall time to a bad key's or value's error line."""
    print(f"## Command line: start to the answer (wall s, median of {runs} runs)\n")
    print(
        markdown_table(
            ["case", "command", "median s", "fastest s", "exit status", "median / floor"],
            bench_cli(runs),
        )
    )
    print(
        "Start-up included: the check of a command line runs before torch, SB3, filterpy, "
        "scipy.stats and pandas are imported. Each command runs in a fresh process; 'floor' is "
        "Python importing Hydra and numpy, same run.\n"
    )


def _micro(seconds: float) -> None:
    """The env, maps, runner, DQN inference and controller tables."""

    print("## Env: random actions, resets included (steps/s)\n")
    rows = []
    for case in ENV_CASES:
        m = bench_env(case, seconds)
        rows.append(
            [
                case.size,
                case.radius,
                case.density,
                case.n_xagents,
                f"{m['steps_s']:,.0f}",
                f"{m['between_resets_s']:,.0f}",
                f"{m['reset_ms']:.3f}",
                f"{m['steps_per_episode']:.0f}",
                f"{m['ratio_to_bare']:.2f}",
            ]
        )
    print(
        markdown_table(
            [
                "size",
                "radius",
                "obstacles",
                "x-agents",
                "steps/s overall",
                "steps/s between resets",
                "ms/reset",
                "steps/episode",
                "ratio to bare grid",
            ],
            rows,
        )
    )
    print(
        "The first row is the headline case. 'bare grid': a numpy grid step with no x-agent and "
        "no line of sight, same run.\n"
    )

    print("## Many o-agents: sabench.parallel_env (PettingZoo), random joint actions\n")
    case, m = EnvCase(64, 5, 0.2, 8), 8
    t = bench_parallel(seconds, case, m)
    row = [
        f"{m} o-agents + {case.n_xagents} x-agents, {case.size}x{case.size}, density "
        f"{case.density}, r {case.radius}",
        f"{t['joint_steps_s']:,.0f}",
        f"{t['agent_steps_s']:,.0f}",
        f"{t['reset_ms']:.2f}",
        f"{t['steps_per_episode']:.0f}",
        f"{t['single_steps_s']:,.0f}",
        f"{t['ratio']:.3f}",
        f"{t['single_x_steps_s']:,.0f}",
        f"{t['ratio_x']:.3f}",
    ]
    header = [
        "case",
        "joint steps/s",
        "o-agent steps/s",
        "ms/reset",
        "steps/episode",
        "single-agent env steps/s (1 x-agent)",
        "ratio",
        f"single-agent env steps/s ({case.n_xagents} x-agents)",
        "ratio",
    ]
    print(markdown_table(header, [row]))
    print(
        f"Resets included, line of sight included; the two envs alternate {3} times in this run; "
        "'ratio': joint steps/s over the single-agent env's steps/s.\n"
    )

    print("## Maps and shortest-path fields (µs)\n")
    rows = []
    for size in (15, 32, 64, 100):
        m = bench_fields(size, seconds / 2)
        rows.append([size, f"{m['map_us']:.0f}", f"{m['field_us']:.0f}"])
    print(markdown_table(["size", "map build (graph)", "next-hop field (one BFS)"], rows))

    print("## Runner: shortest-path flow, full episodes with measurement\n")
    rows = []
    parts = {}
    for size, radius in ((15, 3), (64, 5)):
        m = bench_runner(size, radius, seconds)
        parts[(size, radius)] = (m["steps_episode"], bench_runner_parts(size, radius, seconds))
        rows.append(
            [
                size,
                radius,
                m["episodes"],
                f"{m['episodes_s']:,.0f}",
                f"{m['steps_s']:,.0f}",
                f"{m['steps_episode']:.1f}",
                f"{m['env_us_step']:.2f}",
                f"{m['env_reset_us']:.0f}",
                f"{m['decision_us_step']:.2f}",
                f"{m['added_us_step']:.2f}",
                f"{m['added_us_step'] / m['env_us_step']:.2f}",
            ]
        )
    print(
        markdown_table(
            [
                "size",
                "radius",
                "episodes",
                "episodes/s",
                "steps/s",
                "steps/episode",
                "env step CPU µs",
                "env reset CPU µs",
                "decision CPU µs/step",
                "runner adds CPU µs/step",
                "runner adds / env step",
            ],
            rows,
        )
    )
    print(
        "The same episodes are replayed on the env alone (its reset with the episode's seed, "
        "then the recorded actions); 'runner adds' is the rest of the process CPU, decisions "
        "excluded.\n"
    )
    print(
        "What the runner keeps, each part timed on its own (µs; per step: per-episode parts "
        "divided by the steps of an episode):\n"
    )
    (steps15, parts15), (steps64, parts64) = parts[(15, 3)], parts[(64, 5)]
    table = []
    for (name, us15, per), (_, us64, _) in zip(parts15, parts64, strict=True):
        per_step15 = us15 / steps15 if per == "episode" else us15
        per_step64 = us64 / steps64 if per == "episode" else us64
        table.append(
            [name, per, f"{us15:.2f}", f"{per_step15:.2f}", f"{us64:.2f}", f"{per_step64:.2f}"]
        )
    print(
        markdown_table(
            ["part", "per", "15 / 3: µs", "15 / 3: µs/step", "64 / 5: µs", "64 / 5: µs/step"],
            table,
        )
    )

    print("## DQN inference per decision (pretrained model, µs)\n")
    rows = []
    for radius in (3, 7):
        m = bench_dqn_inference(radius, seconds)
        if m is None:
            rows.append([radius, "no pretrained model", "", "", ""])
            continue
        rows.append(
            [
                radius,
                f"{m['numpy_us']:.2f}",
                f"{m['torch_us']:.2f}",
                f"{m['sb3_us']:.2f}",
                "yes" if m["same_actions"] else "NO",
            ]
        )
    print(
        markdown_table(
            ["radius", "numpy (sabench)", "torch forward", "SB3 predict", "same actions as SB3"],
            rows,
        )
    )
    print("'same actions': the numpy forward pass picks SB3's action on every observation.\n")

    print("## Estimators: one call each (size 15, µs)\n")
    print(
        markdown_table(
            [
                "estimator",
                "H",
                "observe",
                "rollout, first horizon",
                "full rollout (all H)",
                "of which per horizon: actions",
                "per horizon: cells",
            ],
            bench_estimators(15, seconds),
        )
    )
    print("observe: one sighting; a full rollout makes all H action and cell distributions.\n")

    print("## Goal estimator by grid size (default settings, thread CPU)\n")
    rows = []
    for size, density in GOAL_CASES:
        m = bench_goal(size, density)
        rows.append(
            [
                size,
                density,
                "exact" if m["exact"] else "relaxed",
                f"{m['reset_ms']:.2f}",
                f"{m['observe_us']:.0f}",
                f"{m['observe_rollouts_us']:.0f}",
                f"{m['rollout_ms']:.2f}",
                f"{m['memory_mb']:.2f}",
            ]
        )
    print(
        markdown_table(
            [
                "size",
                "obstacles",
                "hops (auto)",
                "reset ms",
                "observe µs/step (no rollouts)",
                "observe µs/step (8 rollouts per track)",
                "full rollout ms (all H)",
                "memory MB",
            ],
            rows,
        )
    )
    print(
        "observe: mean over 3 tracks of 400 steps, rollouts excluded. With exact hops the first "
        "move or rollout of an episode builds every goal's field (in observe, first pass). With "
        "relaxed hops the rollouts' fields enter the updates (second pass).\n"
    )

    print("## Controllers: decision CPU of the o-agent (size 15, radius 3, 1 x-agent)\n")
    print(
        markdown_table(
            [
                "controller",
                "estimator",
                "decision CPU µs/step",
                "ratio to game alone",
                "share of steps decided by the controller",
                "episodes",
                "steps/s",
            ],
            bench_controllers(15, 3, seconds),
        )
    )
    print(
        "Ratios are of the same run. Decision CPU counts the o-agent's reset and every step's "
        "decision, whatever branch decided it.\n"
    )


if __name__ == "__main__":
    main()
