"""When two o-agents collide (``env.oagent_conflicts``; docs/model.md, "Many o-agents").

Nobody blocks anybody, so two o-agents that take the same moves share a cell for as long as
they keep taking them. Counting an ``oagent`` collision for every step of such a shared ride
let one ride dominate a mean (in the game m = 8 baseline one pair, together from t = 2 to 60,
made 45% of all o-agent collisions). The rules:

- ``meet`` (default): a collision is counted when two o-agents *come together*: they end a
  step on one cell they did not share before it, or they swap cells. Staying together, or moving
  on together, is no new meeting; parting and meeting again is.
- ``every_step``: every step two o-agents end on one cell, and every swap (the rule of the
  results made before 2026-12-20).
"""

from __future__ import annotations

from collections.abc import Sequence

from sabench.errors import ConfigError

#: The values of ``env.oagent_conflicts``.
CONFLICTS: tuple[str, ...] = ("meet", "every_step")


def check_conflicts(rule: object) -> None:
    """Raise :class:`ConfigError` unless ``rule`` is one of :data:`CONFLICTS`."""
    if rule not in CONFLICTS:
        raise ConfigError(
            f"'oagent_conflicts' must be one of {', '.join(CONFLICTS)} (got {rule!r})"
        )


def oagent_meetings(
    movers: Sequence[int],
    new: Sequence[int],
    old: Sequence[int],
    at: dict[int, list[int]],
    rule: str,
) -> dict[int, int]:
    """Per moving o-agent, its ``oagent`` collisions of the step (only those with any).

    Args:
        movers: The o-agents on the grid at this step.
        new, old: Every o-agent's cell after and before the step (flat cells).
        at: Cell -> the movers on it after the step.
        rule: ``meet`` or ``every_step`` (module docstring).
    """
    every = rule == "every_step"
    out: dict[int, int] = {}
    for k in movers:
        nk, ok = new[k], old[k]
        met = 0
        for j in at[nk]:
            if j != k and (every or old[j] != ok):
                met += 1
        if ok != nk:  # a swap: j moved from k's new cell onto k's old one
            for j in at.get(ok, ()):
                if old[j] == nk:
                    met += 1
        if met:
            out[k] = met
    return out
