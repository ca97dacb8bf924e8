"""``python -m sabench.bench`` runs its tables (structure only: a benchmark asserts no time)."""

from __future__ import annotations

from sabench.bench import (
    bench_controllers,
    bench_estimators,
    bench_goal,
    bench_runner,
    bench_runner_parts,
)


def test_the_runner_table_replays_the_same_episodes() -> None:
    m = bench_runner(8, 2, 0.2)
    assert m["episodes"] > 0 and m["steps_episode"] > 1
    # The replay on the env alone measured something, and the runner's share is what is left.
    assert m["env_us_step"] > 0 and m["env_reset_us"] > 0
    parts = bench_runner_parts(8, 2, 0.08)
    assert {per for _, _, per in parts} == {"episode", "step"}
    assert all(us > 0 for _, us, _ in parts)


def test_the_estimator_and_controller_tables_have_a_row_each() -> None:
    rows = bench_estimators(8, 0.3)
    assert [r[0] for r in rows] == ["gru", "kalman", "oracle", "goal", "last_action"]
    assert all(len(r) == 7 and float(r[2]) > 0 for r in rows)  # type: ignore[arg-type]
    table = bench_controllers(8, 2, 0.6, rounds=2)
    by = {(r[0], r[1]): r for r in table}
    assert by[("game", "none")][3] == "1.00"  # the reference of the ratios
    assert all(float(r[2]) > 0 for r in table)  # type: ignore[arg-type]


def test_the_goal_table_measures_both_hops() -> None:
    exact = bench_goal(8, 0.1, episodes=1, steps=20, rollouts=2)
    relaxed = bench_goal(8, 0.1, episodes=1, steps=20, rollouts=2, hops="relaxed")
    assert exact["exact"] == 1.0 and relaxed["exact"] == 0.0
    for m in (exact, relaxed):
        assert m["reset_ms"] > 0 and m["observe_us"] > 0 and m["rollout_ms"] > 0
        assert m["observe_rollouts_us"] > 0
        assert m["memory_mb"] > 0


def test_the_many_oagent_table_times_both_envs_in_one_run() -> None:
    from sabench.bench.env import EnvCase
    from sabench.bench.team import bench_parallel

    m = bench_parallel(0.3, EnvCase(16, 3, 0.1, 2), m=3, rounds=2)
    assert m["joint_steps_s"] > 0 and m["single_steps_s"] > 0
    assert m["agent_steps_s"] == 3 * m["joint_steps_s"]
    assert m["ratio"] == m["joint_steps_s"] / m["single_steps_s"]
    assert m["steps_per_episode"] > 1 and m["reset_ms"] > 0
