"""``decision_mem_kb`` counts what the o-agent's components allocate, checked independently.

Each component's ``memory_bytes()`` lists what it holds by name. :func:`held_bytes` finds the
same without knowing any component: it walks the attributes (``vars()``, ``__slots__``, lists,
tuples, dicts, dataclasses, the closures of lazy rollouts, torch modules' parameters and buffers)
and sums ``ndarray.nbytes`` (of the owning array, once), tensor storage bytes (once) and
``sys.getsizeof`` of the containers and objects on the way. It stops at what a component only
borrows: the briefing's :class:`GridMap`, the env and its x-agent policies, and the flow's plan
(the shortest-path field the flow hands a controller and counts itself).

The conventions both sides share, stated once: Python ints are left out (mostly CPython's shared
small ints); floats and a dict's ``(row, col)`` keys count at every place they are held (the
components' stated per-entry cost); array and tensor headers are left out. With those, the two
counts agree to :data:`SLACK_BYTES` (the game controller's ``chi``, a setting it does not count).

:func:`test_reset_matches_tracemalloc` checks the per-map arrays once more, against what
``tracemalloc`` sees ``reset`` keep.
"""

from __future__ import annotations

import sys
import tracemalloc
import types
from dataclasses import dataclass

import numpy as np
import pytest
import torch
from torch import nn

from sabench.config import controller_config, estimator_config
from sabench.controllers import CONTROLLERS, Briefing, Percept, SituationalAgent
from sabench.envs.grid import GridWorldEnv
from sabench.envs.maps import GridMap
from sabench.envs.xagents import XAgentPolicy
from sabench.estimators import ESTIMATORS
from tests.helpers import tiny_config

#: Grid sides the counts are compared at.
SIZES = (15, 40)
#: Observation radius of every case.
RADIUS = 3
#: x-agents per world: several, so that episodes end with tracks and rollouts held.
N_XAGENTS = 6
#: Largest allowed difference between ``memory_bytes()`` and the independent count, in bytes.
#: Below the smallest per-map array (Kalman's free-cell grid, 225 B at L = 15) and below one
#: Kalman rollout's moments (480 B), so dropping any of them fails.
SLACK_BYTES = 32
#: (controller, estimator) pairs under test.
CASES = [("game", "gru"), ("game", "kalman"), ("game", "last_action"), ("dijkstra", "none")]
#: Types a component only borrows from the world: never counted, never walked into.
BORROWED: tuple[type, ...] = (GridMap, GridWorldEnv, XAgentPolicy)


@dataclass
class Count:
    """An independent count of the bytes a component holds.

    Attributes:
        arrays: Bytes of numpy arrays (``nbytes`` of each owning array) and tensor storages.
        objects: Bytes of containers, objects and floats (``sys.getsizeof``).
    """

    arrays: int = 0
    objects: int = 0

    @property
    def total(self) -> int:
        """All bytes."""
        return self.arrays + self.objects


def _cell_key(x: object) -> bool:
    return isinstance(x, tuple) and all(isinstance(v, int) for v in x)


def held_bytes(root: object, borrowed: tuple[object, ...] = ()) -> Count:
    """Bytes reachable from ``root``'s attributes, not counting ``root``'s own object.

    Args:
        root: A controller or an estimator.
        borrowed: Objects it holds but does not own (by identity), besides :data:`BORROWED`.

    Raises:
        TypeError: on an object of a kind the walk does not know (extend it, do not skip it).
    """
    count = Count()
    seen = {id(x) for x in borrowed}
    storages: set[int] = set()
    size = sys.getsizeof

    def attributes(obj: object) -> list[object]:
        out = list(vars(obj).values()) if hasattr(obj, "__dict__") else []
        for cls in type(obj).__mro__:
            out += [getattr(obj, s) for s in getattr(cls, "__slots__", ()) if hasattr(obj, s)]
        return out

    stack = attributes(root)
    while stack:
        obj = stack.pop()
        if isinstance(obj, float):  # counted wherever held, like a dict entry's value
            count.objects += size(obj)
            continue
        if isinstance(obj, (bool, int, str, type(None))) or id(obj) in seen:
            continue
        seen.add(id(obj))
        if isinstance(obj, (*BORROWED, type, types.ModuleType)):
            continue
        if isinstance(obj, np.ndarray):
            owner = obj
            while isinstance(owner.base, np.ndarray):
                owner = owner.base
            if owner is obj or id(owner) not in seen:
                seen.add(id(owner))
                count.arrays += owner.nbytes
        elif isinstance(obj, torch.Tensor):
            storage = obj.untyped_storage()
            if storage.data_ptr() not in storages:
                storages.add(storage.data_ptr())
                count.arrays += storage.nbytes()
        elif isinstance(obj, nn.Module):
            stack += [*obj.parameters(), *obj.buffers()]
        elif isinstance(obj, dict):
            count.objects += size(obj)
            for x in (*obj.keys(), *obj.values()):
                if _cell_key(x):  # a cell key counts per entry, as the components state it
                    count.objects += size(x)
                else:
                    stack.append(x)
        elif isinstance(obj, (list, tuple, set, frozenset)):
            count.objects += size(obj)
            stack += list(obj)
        elif isinstance(obj, np.generic):
            count.objects += size(obj)
        elif isinstance(obj, types.FunctionType) and obj.__module__.startswith("sabench"):
            # A lazy rollout's step: what its closure captured is held by the rollout.
            stack += [c.cell_contents for c in obj.__closure__ or ()]
        elif type(obj).__module__.split(".")[0] in ("sabench", "filterpy"):
            # An attribute dict as a plain dict of its entries (see attr_dict_bytes: CPython's
            # key sharing makes the real one's size depend on the process's history).
            count.objects += size(obj) + (size(dict(vars(obj))) if hasattr(obj, "__dict__") else 0)
            stack += attributes(obj)
        elif callable(obj):
            continue  # library functions held as attributes (filterpy keeps np.linalg.inv)
        else:
            raise TypeError(f"held_bytes does not know {type(obj).__name__}: extend it")
    return count


def build_agent(
    controller: str, estimator: str, size: int
) -> tuple[SituationalAgent, GridWorldEnv]:
    """An agent and an env built from configs the way the runner's job does."""
    changes: dict[str, object] = {"size": size, "radius": RADIUS, "env": {"n_xagents": N_XAGENTS}}
    cfg = tiny_config(
        controller=CONTROLLERS[controller](), estimator=ESTIMATORS[estimator](), **changes
    )
    agent = SituationalAgent(
        controller_config(cfg).build(cfg.radius), estimator_config(cfg).build(), cfg.trust_horizon
    )
    return agent, cfg.env.build(cfg.size, cfg.radius)


def briefing_of(env: GridWorldEnv) -> Briefing:
    """The briefing the runner hands the o-agent."""
    return Briefing(env.grid_map, env.agent_pos, env.goal, env.radius)


def play(agent: SituationalAgent, env: GridWorldEnv, seed: int) -> None:
    """One episode of ``agent`` on ``env`` (the runner's loop, without its measuring)."""
    obs, _ = env.reset(seed=seed)
    agent.reset(briefing_of(env), env)
    t, done = 0, False
    while not done:
        action, _ = agent.act(Percept(t, obs, env.agent_pos, env.observed_cells()))
        obs, _, terminated, truncated, _ = env.step(action)
        done, t = terminated or truncated, t + 1


def play_until_tracked(agent: SituationalAgent, env: GridWorldEnv) -> None:
    """Play episodes until one ends with x-agents tracked (if the estimator tracks any)."""
    for seed in range(10):
        play(agent, env, seed)
        if not agent.estimator.active or agent.estimator.tracks:
            return
    raise AssertionError("no episode ended with a tracked x-agent: the check would be empty")


def check_component(component: object, agent: SituationalAgent) -> tuple[int, Count]:
    """``memory_bytes()`` of ``component`` and the independent count, asserted to agree."""
    reported = component.memory_bytes()  # type: ignore[attr-defined]
    counted = held_bytes(component, borrowed=(agent.path,))
    name = type(component).__name__
    assert abs(reported - counted.total) <= SLACK_BYTES, (
        f"{name}: memory_bytes() = {reported} B but it holds {counted.total} B "
        f"({counted.arrays} B of arrays, {counted.objects} B of Python objects)"
    )
    return reported, counted


@pytest.mark.parametrize(("controller", "estimator"), [*CASES, ("game", "oracle")])
def test_counts_match_after_an_episode(controller: str, estimator: str) -> None:
    """At the end of an episode (when the runner reads it) the count is what is held."""
    for size in SIZES:
        agent, env = build_agent(controller, estimator, size)
        play_until_tracked(agent, env)
        check_component(agent.estimator, agent)
        check_component(agent.controller, agent)
        if agent.estimator.active:
            assert agent.estimator._rollouts, "the episode should end with a rollout held"


@pytest.mark.parametrize(("controller", "estimator"), CASES)
def test_counts_grow_with_the_grid(controller: str, estimator: str) -> None:
    """Right after reset, the per-map arrays are all that changes with ``L``; they are counted."""
    reported, held = {}, {}
    for size in SIZES:
        agent, env = build_agent(controller, estimator, size)
        env.reset(seed=0)
        agent.reset(briefing_of(env), env)
        reported[size], counted = check_component(agent.estimator, agent)
        check_component(agent.controller, agent)
        held[size] = counted.total
    small, large = SIZES
    assert reported[large] - reported[small] == held[large] - held[small]
    # What each estimator builds per map, in bytes per cell.
    # GRU: its table row (one intp), legal-move mask (4 float32) and the propagation's
    # pattern (one intp) and neighbours (4 intp).
    per_cell = {"gru": 8 + 4 * 4 + 8 + 4 * 8, "kalman": 1}.get(estimator, 0)
    assert reported[large] - reported[small] == per_cell * (large**2 - small**2)


@pytest.mark.parametrize("estimator", ["gru", "kalman"])
def test_reset_matches_tracemalloc(estimator: str) -> None:
    """What a first ``reset`` keeps allocated (traced) is what ``memory_bytes()`` adds.

    A first estimator is reset once to warm numpy's and torch's one-time caches; a second, fresh
    one (its per-map arrays still empty) is reset under ``tracemalloc``.
    """
    agent, env = build_agent("game", estimator, SIZES[-1])
    env.reset(seed=0)
    briefing = briefing_of(env)
    agent.estimator.reset(briefing)
    est = build_agent("game", estimator, SIZES[-1])[0].estimator
    before = est.memory_bytes()
    tracemalloc.start()
    try:
        start = tracemalloc.get_traced_memory()[0]
        est.reset(briefing)
        kept = tracemalloc.get_traced_memory()[0] - start
    finally:
        tracemalloc.stop()
    added = est.memory_bytes() - before
    assert added > 0
    # Traced but not counted: array headers (about 100 B each) and the fresh empty dicts of
    # reset (the ones they replace were allocated before tracing, so their release is unseen).
    assert 0 <= kept - added <= 1024, (kept, added)


def test_plan_field_matches_tracemalloc() -> None:
    """The flow's plan (a :class:`NextHopField` the flow counts) reports what it allocated."""
    env = build_agent("game", "none", SIZES[-1])[1]
    env.reset(seed=0)
    world = env.grid_map
    goal = env.goal[0] * world.size + env.goal[1]
    tracemalloc.start()
    try:
        start = tracemalloc.get_traced_memory()[0]
        plan = world.field_to(goal)
        for cell in world.free:  # every distance memoised: the dict at its largest
            plan.distance(int(cell))
        kept = tracemalloc.get_traced_memory()[0] - start
    finally:
        tracemalloc.stop()
    # The ints below 257 are shared, so nbytes() is an upper bound by at most 28 B each.
    assert 0 <= plan.nbytes() - kept <= 28 * 257 + 1024, (plan.nbytes(), kept)


def test_dqn_counts_its_weights() -> None:
    """The DQN controller holds its q-network's weights."""
    from sabench.controllers import FlowSettings

    cfg = CONTROLLERS["dqn"](train_if_missing=False)
    # The committed model is the default flow's (the GRU live, trust_horizon 7).
    controller = cfg.build(RADIUS, FlowSettings(ESTIMATORS["gru"](), 7))
    agent = SituationalAgent(controller, ESTIMATORS["none"]().build(), 7)
    env = GridWorldEnv(size=SIZES[0], radius=RADIUS, n_xagents=N_XAGENTS)
    play(agent, env, 0)
    # Its weights are all the arrays it holds; the lists of layers around them (about 600 B)
    # are left out by dqn.py's count.
    counted = held_bytes(controller, borrowed=(agent.path,))
    assert counted.arrays > 0
    assert controller.memory_bytes() == counted.arrays
