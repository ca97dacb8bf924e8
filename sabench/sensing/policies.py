"""Sensing policies: which window around the o-agent is scanned at each step.

The env observes at the largest radius a policy may use (``sensing.r_max``, default the run's
``radius``); before each decision the policy chooses the window actually scanned from what the
o-agent knows (its position, its plan, the beliefs of the last step), and only the x-agents
inside that window reach the o-agent. Line of sight is the env's: a cell of a smaller window is
seen exactly when the env sees it.

Cost of a step (``sensing_cells``): the window's cells (``(2r + 1)**2`` for a square of radius
``r``; 0 for a blind step) plus, for every x-agent inside the window, the cells its line of sight
crosses (what the scan checks for obstacles). The window is the o-agent's decision and timed as
such; the cost is counted by the runner from the true x-agents, never shown to the o-agent.

- ``fixed``: the square of radius ``r_max`` every step (the paper's sensing).
- ``periodic``: that square every ``k`` steps (steps ``0, k, 2k, ...``), blind in between.
- ``risk``: a window whose radius is chosen each step in ``[r_min, r_max]`` (rule in
  :class:`RiskSensing`).
- ``heading``: a rectangle ahead of the o-agent's planned move: ``r_max`` cells ahead, ``back``
  behind, ``side`` to either side (with ``shape`` diamond: cut to Manhattan distance ``r_max``).
- ``diamond``: the cells within Manhattan distance ``r_max`` every step (:class:`DiamondSensing`).

``risk`` and ``heading`` take a ``shape`` (default ``diamond``): windows cut to the Manhattan
ball of their radius (a diamond of radius ``r`` has ``2r(r + 1) + 1`` cells), or ``square``
ones.
"""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from sabench.percept import XAgentBelief
from sabench.types import MOVES, Cell

#: Window shapes: the box itself, or the box cut to a Manhattan ball (``Window.manhattan``).
SHAPES: tuple[str, ...] = ("square", "diamond")


@functools.lru_cache(maxsize=4096)
def _cells(up: int, down: int, left: int, right: int, manhattan: int | None) -> int:
    if manhattan is None:
        return (up + down + 1) * (left + right + 1)
    total = 0
    for dr in range(-up, down + 1):
        half = manhattan - abs(dr)
        if half >= 0:
            total += max(0, min(right, half) + min(left, half) + 1)
    return total


@dataclass(frozen=True)
class Window:
    """A scanned window relative to the o-agent: rows ``[-up, down]``, columns ``[-left,
    right]`` (all >= 0), cut to the cells within Manhattan distance ``manhattan`` where that is
    set, or nothing (``blind``)."""

    up: int = 0
    down: int = 0
    left: int = 0
    right: int = 0
    blind: bool = False
    manhattan: int | None = None

    @classmethod
    def square(cls, r: int) -> Window:
        """The ``(2r + 1)``-square; blind at ``r = 0`` (the env's ``r = 0`` observes nothing)."""
        return cls(r, r, r, r, blind=r <= 0)

    @classmethod
    def diamond(cls, r: int) -> Window:
        """The cells within Manhattan distance ``r`` (``2r(r + 1) + 1`` of them); blind at 0."""
        return cls(r, r, r, r, blind=r <= 0, manhattan=r)

    @classmethod
    def of_shape(cls, shape: str, r: int) -> Window:
        """``square(r)`` or ``diamond(r)`` by name (:data:`SHAPES`)."""
        return cls.diamond(r) if shape == "diamond" else cls.square(r)

    def within(self, r: int) -> Window:
        """This window cut to the env's square of radius ``r`` (what the env can sense): a
        window never charges, or lets through, a cell the env cannot see."""
        if self.blind or max(self.up, self.down, self.left, self.right) <= r:
            return self
        if r <= 0:
            return Window.square(0)
        return replace(
            self,
            up=min(self.up, r),
            down=min(self.down, r),
            left=min(self.left, r),
            right=min(self.right, r),
        )

    def cut(self, shape: str, r: int) -> Window:
        """This window, cut to the Manhattan ball of radius ``r`` when ``shape`` is diamond."""
        return replace(self, manhattan=r) if shape == "diamond" else self

    @property
    def cells(self) -> int:
        """Cells scanned (0 when blind)."""
        if self.blind:
            return 0
        return _cells(self.up, self.down, self.left, self.right, self.manhattan)

    @property
    def reach(self) -> int:
        """The largest Chebyshev distance the window reaches."""
        if self.blind:
            return 0
        box = max(self.up, self.down, self.left, self.right)
        return box if self.manhattan is None else min(box, self.manhattan)

    def contains(self, dr: int, dc: int) -> bool:
        """Whether the relative cell ``(dr, dc)`` is scanned."""
        return (
            not self.blind
            and -self.up <= dr <= self.down
            and -self.left <= dc <= self.right
            and (self.manhattan is None or abs(dr) + abs(dc) <= self.manhattan)
        )


class SensingPolicy(ABC):
    """Chooses the window of each step.

    Args:
        r_max: The largest radius the policy may use (the env's radius).
    """

    name: str = "fixed"

    def __init__(self, r_max: int) -> None:
        self.r_max = r_max

    def reset(self) -> None:  # noqa: B027 - optional hook
        """A new episode."""

    @abstractmethod
    def window(
        self,
        t: int,
        pos: Cell,
        planned: int,
        beliefs: Sequence[XAgentBelief],
        since_seen: int | None,
    ) -> Window:
        """The window of step ``t``.

        Args:
            t: The step.
            pos: The o-agent's cell.
            planned: Its shortest-path action from ``pos`` (its heading).
            beliefs: What the flow handed the controller at the previous step.
            since_seen: Steps since any x-agent was last sensed (None if none was yet).
        """


class FixedSensing(SensingPolicy):
    """The square of radius ``r_max`` every step."""

    name = "fixed"

    def window(self, t, pos, planned, beliefs, since_seen):  # type: ignore[no-untyped-def]
        return Window.square(self.r_max)


class DiamondSensing(SensingPolicy):
    """The cells within Manhattan distance ``r_max`` every step.

    Agents move one cell a step along the grid's four directions, so an x-agent can meet the
    o-agent (same cell or a swap) at its next step only from within Manhattan distance 2, and
    within ``n`` steps only from within ``2n``: the diamond holds exactly the cells from which a
    collision can come within ``r_max / 2`` steps; the square's corners add only cells from which
    none can come that soon.
    """

    name = "diamond"

    def window(self, t, pos, planned, beliefs, since_seen):  # type: ignore[no-untyped-def]
        return Window.diamond(self.r_max)


class PeriodicSensing(SensingPolicy):
    """The square of radius ``r_max`` at steps ``0, k, 2k, ...``, blind in between."""

    name = "periodic"

    def __init__(self, r_max: int, k: int) -> None:
        super().__init__(r_max)
        self.k = k

    def window(self, t, pos, planned, beliefs, since_seen):  # type: ignore[no-untyped-def]
        return Window.square(self.r_max if t % self.k == 0 else 0)


class RiskSensing(SensingPolicy):
    """A window (diamond or square, ``shape``) whose radius follows the risk of what is tracked.

    Each step, in order:

    1. **danger**: some belief of the last step (an x-agent in sight or recently seen) puts at
       least ``flag_prob`` on a cell within ``reach`` steps of the o-agent, or its prediction
       risk at its next horizon exceeds ``R_max`` (``risk_by_age``, from the estimator's
       calibration; without one, every tracked x-agent counts as risky) -> ``r_max``;
    2. **tracked**: some x-agent was sensed within ``hold`` steps -> ``r_track``;
    3. **nothing tracked**: ``r_min``, widened by one every ``grow_every`` steps (0: never) since
       the x-agent stopped counting as tracked (since the start if nothing was sensed yet), up
       to ``r_max``.

    Args:
        r_max: Largest radius.
        r_min: Radius with nothing tracked.
        r_track: Radius while something is tracked but not dangerous.
        reach: Steps within which a predicted cell counts as near the o-agent.
        flag_prob: Probability that flags a predicted cell.
        hold: Steps after a sighting during which the x-agent counts as tracked.
        grow_every: Steps since the last sighting per unit of widening (0: no widening).
        risk_by_age: ``R(a + 1)`` per age ``a``, or None.
        r_risk: ``R_max``.
        shape: ``square`` or ``diamond`` (:class:`DiamondSensing`): the windows' shape.
    """

    name = "risk"

    def __init__(
        self,
        r_max: int,
        r_min: int,
        r_track: int,
        reach: int,
        flag_prob: float,
        hold: int,
        grow_every: int,
        risk_by_age: npt.NDArray[np.float64] | None = None,
        r_risk: float = 0.3,
        shape: str = "diamond",
    ) -> None:
        super().__init__(r_max)
        self.shape = shape
        self.r_min = r_min
        self.r_track = r_track
        self.reach = reach
        self.flag_prob = flag_prob
        self.hold = hold
        self.grow_every = grow_every
        self.risk_by_age = risk_by_age
        self.r_risk = r_risk

    def _risky(self, belief: XAgentBelief, pos: Cell) -> bool:
        if self.risk_by_age is None:
            return True
        age = belief.steps_since_seen
        return age >= len(self.risk_by_age) or bool(self.risk_by_age[age] > self.r_risk)

    def _near(self, belief: XAgentBelief, pos: Cell) -> bool:
        cells = belief.next_cells or ({belief.cell: 1.0} if belief.cell is not None else {})
        reach = self.reach
        for (r, c), p in cells.items():
            if p >= self.flag_prob and abs(r - pos[0]) + abs(c - pos[1]) <= reach:
                return True
        return False

    def window(self, t, pos, planned, beliefs, since_seen):  # type: ignore[no-untyped-def]
        for b in beliefs:
            if self._near(b, pos) or self._risky(b, pos):
                return Window.of_shape(self.shape, self.r_max)
        if since_seen is not None and since_seen <= self.hold:
            return Window.of_shape(self.shape, self.r_track)
        # Nothing tracked: widen with the time since the last sighting (since the start if none).
        waited = t if since_seen is None else since_seen - self.hold - 1
        r = self.r_min
        if self.grow_every > 0:
            r += waited // self.grow_every
        return Window.of_shape(self.shape, min(r, self.r_max))


class HeadingSensing(SensingPolicy):
    """A rectangle ahead of the planned move: ``r_max`` ahead, ``back`` behind, ``side`` wide
    (``back`` and ``side`` at most ``r_max``: the env senses no further); with ``shape`` diamond,
    cut to the cells within Manhattan distance ``r_max``."""

    name = "heading"

    def __init__(self, r_max: int, back: int, side: int, shape: str = "diamond") -> None:
        super().__init__(r_max)
        self.back = back
        self.side = side
        self.shape = shape

    def window(self, t, pos, planned, beliefs, since_seen):  # type: ignore[no-untyped-def]
        if self.r_max <= 0:
            return Window.square(0)
        # The env senses the square of radius r_max: the box never reaches past it.
        ahead, back, side = self.r_max, min(self.back, self.r_max), min(self.side, self.r_max)
        dr, dc = MOVES[planned]
        if dr < 0:  # up
            box = Window(ahead, back, side, side)
        elif dr > 0:  # down
            box = Window(back, ahead, side, side)
        elif dc < 0:  # left
            box = Window(side, side, ahead, back)
        else:
            box = Window(side, side, back, ahead)  # right
        return box.cut(self.shape, ahead)
