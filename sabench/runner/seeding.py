"""One master seed drives every random source (docs/model.md, "Measured per episode").

The episode seed depends only on ``(seed, episode)``: never on the controller, the estimator or
the radius, so episode ``i`` of seed ``s`` is the same world everywhere and comparisons are paired.
"""

from __future__ import annotations

import numpy as np


def episode_seed(seed: int, episode: int) -> int:
    """The env seed of episode ``episode`` under master seed ``seed`` (a 63-bit integer)."""
    state = np.random.SeedSequence([seed, episode]).generate_state(2, dtype=np.uint32)
    return (int(state[0]) << 31) ^ int(state[1])


def component_seed(seed: int, episode: int, component: str) -> int:
    """A seed for a component's own randomness (an epsilon-greedy controller, say).

    Different components get independent streams; none of them touches the world's.
    """
    salt = int.from_bytes(component.encode()[:8].ljust(8, b"\0"), "little")
    state = np.random.SeedSequence([seed, episode, salt]).generate_state(2, dtype=np.uint32)
    return (int(state[0]) << 31) ^ int(state[1])
