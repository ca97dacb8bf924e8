"""One timing loop for two envs: ``sabench.parallel_env`` and POGEMA, run in their own venvs.

A standalone script (stdlib, numpy and the env's own package, nothing else of sabench's): POGEMA
pins gymnasium 0.28 and numpy < 2, so it runs in ``.venv-pogema`` while sabench runs in ``.venv``,
and :mod:`sabench.bench.pogema` starts one worker of each and alternates them. A worker reads one
JSON request a line on stdin (``{"m": 8, "seconds": 2.0, "min_resets": 1}``: ``m`` agents, at
least ``seconds`` and at least ``min_resets`` resets) and answers one JSON line on stdout.

The loop is the same for both envs:

- Actions: one list of 2**20 uniform draws in ``0..3`` (numpy's generator, seed 0) made before the
  clock starts; each joint step takes the next ``m`` of them (a list slice), whoever is live.
  sabench takes them as a dict over its live agents (PettingZoo's parallel API), POGEMA as its
  list of ``m`` (its own API; it ignores a finished agent's entry).
- Episodes: 256 steps at most (sabench's ``max_steps`` = 4 x size = 256 on 64 x 64, POGEMA's
  ``max_episode_steps`` = 256), ending earlier when every o-agent has reached its goal (POGEMA's
  ``on_target="finish"``: an agent at its goal leaves the grid). A reset follows each episode,
  timed apart, inside the clock.
- The grid: ``size`` x ``size``, obstacle density, observation radius, ``m`` agents; sabench adds
  ``n_xagents`` x-agents (its world: they move every step and are seen), POGEMA has none.
- Each env is made and reset once (seed 0) before the first request; sabench's later resets
  continue its seed's stream, POGEMA's take seeds 1, 2, ... (its map is a function of the seed).

Example (from the repository root)::

    .venv-pogema/bin/python sabench/bench/pogema_loop.py pogema --size 64 --radius 5
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

# Run as a script, this folder comes first on sys.path, where ``pogema.py`` (the driver) would
# shadow the POGEMA package: drop it (sabench itself is found as an installed package).
if sys.path and Path(sys.path[0] or ".").resolve() == Path(__file__).resolve().parent:
    del sys.path[0]

import numpy as np

#: Uniform actions drawn before any clock starts (the same list in both workers).
N_ACTIONS = 1 << 20


def _actions() -> list[int]:
    return np.random.default_rng(0).integers(0, 4, size=N_ACTIONS).tolist()


class _Sabench:
    """``sabench.parallel_env``: dict actions over the live agents; done when no agent is live."""

    def __init__(self, size: int, radius: int, density: float, m: int, n_xagents: int) -> None:
        import sabench

        self.env = sabench.parallel_env(
            size=size,
            radius=radius,
            obstacle_density=density,
            n_xagents=n_xagents,
            n_oagents=m,
            max_steps=4 * size,
        )
        self.env.reset(seed=0)

    def run(
        self, seconds: float, min_resets: int, actions: list[int], i: int
    ) -> tuple[int, float, int, float, int]:
        env = self.env
        m = env.world.n_oagents
        step = env.step
        clock = time.perf_counter
        steps = resets = 0
        reset_s = 0.0
        t0 = clock()
        while clock() - t0 < seconds or resets < min_resets:
            for _ in range(32):
                if i + m > N_ACTIONS:
                    i = 0
                step(dict(zip(env.agents, actions[i : i + m])))  # noqa: B905 - live <= m
                i += m
                steps += 1
                if not env.agents:
                    r0 = clock()
                    env.reset()
                    reset_s += clock() - r0
                    resets += 1
        return steps, clock() - t0, resets, reset_s, i


class _Pogema:
    """POGEMA's own API: a list of ``m`` actions; done when every agent is terminated or
    truncated."""

    def __init__(self, size: int, radius: int, density: float, m: int, n_xagents: int) -> None:
        from pogema import GridConfig, pogema_v0

        del n_xagents  # POGEMA has no x-agents
        self.config = GridConfig(
            size=size,
            density=density,
            obs_radius=radius,
            num_agents=m,
            max_episode_steps=4 * size,
            on_target="finish",
            seed=0,
        )
        self.env = pogema_v0(grid_config=self.config)
        self.env.reset()
        self.episode = 0

    def run(
        self, seconds: float, min_resets: int, actions: list[int], i: int
    ) -> tuple[int, float, int, float, int]:
        env = self.env
        m = self.config.num_agents
        step = env.step
        clock = time.perf_counter
        steps = resets = 0
        reset_s = 0.0
        t0 = clock()
        while clock() - t0 < seconds or resets < min_resets:
            for _ in range(32):
                if i + m > N_ACTIONS:
                    i = 0
                _, _, terminated, truncated, _ = step(actions[i : i + m])
                i += m
                steps += 1
                if all(terminated) or all(truncated):
                    r0 = clock()
                    self.episode += 1
                    # POGEMA draws its map, starts and goals from its config's seed.
                    self.config.seed = self.episode
                    env.reset()
                    reset_s += clock() - r0
                    resets += 1
        return steps, clock() - t0, resets, reset_s, i


ENVS = {"sabench": _Sabench, "pogema": _Pogema}


def versions(name: str) -> dict[str, str]:
    """Python, numpy and the env package's versions (gymnasium's too) of this process."""
    import gymnasium

    out = {
        "python": platform.python_version(),
        "numpy": np.__version__,
        "gymnasium": gymnasium.__version__,
    }
    if name == "pogema":
        import pogema

        out["pogema"] = pogema.__version__
    else:
        from importlib.metadata import version

        out["sabench"] = version("sabench")
        out["pettingzoo"] = version("pettingzoo")
    return out


def serve(name: str, size: int, radius: int, density: float, n_xagents: int) -> None:
    """Answer requests from stdin until it closes (module docstring)."""
    actions = _actions()
    made: dict[int, Any] = {}
    cursor: dict[int, int] = {}
    print(json.dumps({"ready": name, "versions": versions(name)}), flush=True)
    for line in sys.stdin:
        if not line.strip():
            continue
        req = json.loads(line)
        m = int(req["m"])
        if m not in made:
            made[m] = ENVS[name](size, radius, density, m, n_xagents)
            cursor[m] = 0
        steps, wall, resets, reset_s, cursor[m] = made[m].run(
            float(req["seconds"]), int(req.get("min_resets", 1)), actions, cursor[m]
        )
        answer = {"steps": steps, "seconds": wall, "resets": resets, "reset_s": reset_s}
        print(json.dumps(answer), flush=True)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("env", choices=sorted(ENVS))
    parser.add_argument("--size", type=int, default=64)
    parser.add_argument("--radius", type=int, default=5)
    parser.add_argument("--density", type=float, default=0.2)
    parser.add_argument("--n-xagents", type=int, default=8)
    args = parser.parse_args(argv)
    serve(args.env, args.size, args.radius, args.density, args.n_xagents)


if __name__ == "__main__":
    main()
