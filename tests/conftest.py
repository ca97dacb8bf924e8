"""Shared helpers: put an env on a hand-built world.

``GridWorldEnv`` draws its world in ``reset()``. :func:`place` overwrites that world with one built
by hand, setting every private field exactly as ``reset()`` does, so a test can put the o-agent,
its goal, the obstacles and the x-agents where it wants. Use it as the ``place`` fixture or import
it (``from tests.conftest import place``). ``test_place_mirrors_reset`` checks that it still does
what ``reset()`` does.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np
import pytest

from sabench.envs.grid import GridWorldEnv
from sabench.envs.maps import GridMap, NextHopField, UniformStream, World
from sabench.envs.xagents import XAGENT_POLICIES
from sabench.types import Cell, ObsArray


def grid(*rows: str) -> np.ndarray:
    """A bool obstacle map from strings: ``#`` is an obstacle, anything else is free."""
    out = np.array([[ch == "#" for ch in row] for row in rows], dtype=bool)
    assert out.ndim == 2 and out.shape[0] == out.shape[1], "a map must be square"
    return out


def _farthest(grid_map: GridMap, start: int) -> int:
    """A default x-agent goal: the free cell farthest from ``start`` (lowest index on ties)."""
    dist = NextHopField.bfs(grid_map, start).distances()  # symmetric between free cells
    dist[grid_map.obstacles.ravel()] = -1  # the BFS also reaches obstacles (dead ends)
    return int(np.argmax(dist))


def place(
    env: GridWorldEnv,
    obstacles: np.ndarray,
    agent: Cell,
    goal: Cell,
    xagents: Sequence[Cell] = (),
    xgoals: Sequence[Cell] | None = None,
    epsilon: float | None = None,
) -> ObsArray:
    """Replace ``env``'s world by a hand-built one and return the new observation.

    Args:
        env: An env on which ``reset()`` was called (its ``np_random`` seeds the x-agents' stream).
        obstacles: Bool array ``(size, size)``, True at obstacles.
        agent: The o-agent's cell ``(row, col)``.
        goal: The o-agent's goal.
        xagents: The x-agents' cells (their count replaces ``env.n_xagents``).
        xgoals: The x-agents' goals; None gives each the reachable cell farthest from its start.
        epsilon: The x-agents' epsilon; None keeps ``env.epsilon``.
    """
    size = env.size
    obstacles = np.asarray(obstacles, dtype=bool)
    assert obstacles.shape == (size, size), (obstacles.shape, size)
    grid_map = GridMap(obstacles.copy())
    flat = [r * size + c for r, c in (agent, *xagents)]
    for cell in flat:
        assert not grid_map.obstacles.flat[cell], f"{divmod(cell, size)} is an obstacle"
    assert len(set(flat)) == len(flat), "starts must be distinct"
    if xgoals is None:
        xgoal_flat = [_farthest(grid_map, s) for s in flat[1:]]
    else:
        assert len(xgoals) == len(xagents)
        xgoal_flat = [r * size + c for r, c in xgoals]
    goals = (goal[0] * size + goal[1], *xgoal_flat)
    fields = tuple(NextHopField.bfs(grid_map, g) for g in goals)
    for s, g, f in zip(flat, goals, fields, strict=True):
        assert s != g and f.reachable(s), f"{divmod(g, size)} unreachable from {divmod(s, size)}"
    world = World(grid_map, tuple(flat), goals, fields)

    # Everything below mirrors GridWorldEnv.reset(): one x-agent stream spawned from the env's
    # generator (what reset() does, directly or through xagents.spawn_xagents), then every field.
    env._world = world
    env.n_xagents = len(xagents)
    eps = env.epsilon if epsilon is None else float(epsilon)
    stream = UniformStream(np.random.default_rng(env.np_random.integers(2**63)))
    policy_cls = XAGENT_POLICIES[env.xagent_policy]
    env._xpolicies = [
        policy_cls(grid_map, stream, eps, world.starts[i], world.goals[i], world.fields[i])
        for i in range(1, len(flat))
    ]
    env._pos = divmod(world.starts[0], size)
    env._xpos = [divmod(s, size) for s in world.starts[1:]]
    pad = env.radius
    occ = np.ones((size + 2 * pad, size + 2 * pad), dtype=np.float32)
    occ[pad : pad + size, pad : pad + size] = grid_map.obstacles
    env._occ = occ
    env._t = 0
    env._blocked = grid_map.blocked
    env._goal_field = world.fields[0]
    env._goal_cell = world.goals[0]
    env._goal_rc = divmod(world.goals[0], size)
    env._dist = world.fields[0].distance(world.starts[0])
    return env._observe()


def make_env(size: int, radius: int = 1, **kwargs: object) -> GridWorldEnv:
    """A reset env (seed 0) with no obstacles drawn, ready for :func:`place`."""
    kwargs.setdefault("obstacle_density", 0.0)
    env = GridWorldEnv(size=size, radius=radius, **kwargs)  # type: ignore[arg-type]
    env.reset(seed=0)
    return env


@pytest.fixture(name="place")
def _place() -> Callable[..., ObsArray]:
    return place


@pytest.fixture(name="make_env")
def _make_env() -> Callable[..., GridWorldEnv]:
    return make_env


@pytest.fixture(name="grid")
def _grid() -> Callable[..., np.ndarray]:
    return grid


# --- Tests write nothing into the checkout -----------------------------------------------------
#: The checkout's top; what a test writes goes under pytest's temporary folders instead.
ROOT = Path(__file__).resolve().parents[1]
#: Files under the checkout's outputs/ when the session started.
_OUTPUTS_AT_START: set[Path] = set()


def _outputs_files() -> set[Path]:
    outputs = ROOT / "outputs"
    return {p for p in outputs.rglob("*") if p.is_file()} if outputs.is_dir() else set()


@pytest.fixture(autouse=True, scope="session")
def _models_made_on_demand_stay_in_a_temporary_folder(
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[None]:
    """A model or calibration made on demand by a test goes to a folder of the session's, not
    to the checkout's outputs/models/ (where a user's own would be)."""
    import sabench.models as models

    old = models.TRAINED_MODELS
    models.TRAINED_MODELS = tmp_path_factory.mktemp("models-on-demand")
    yield
    models.TRAINED_MODELS = old


def pytest_sessionstart(session: pytest.Session) -> None:
    _OUTPUTS_AT_START.update(_outputs_files())


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Fail the session if a test left files in the checkout's outputs/."""
    new = sorted(_outputs_files() - _OUTPUTS_AT_START)
    if new:
        shown = ", ".join(str(p.relative_to(ROOT)) for p in new[:5])
        print(f"\nthe tests left {len(new)} file(s) in the checkout: {shown}", file=sys.stderr)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
