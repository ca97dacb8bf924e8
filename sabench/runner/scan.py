"""What a scan delivers: the detections sensed inside the window paid for, and nothing else.

The env senses the whole square of its radius; a sensing policy pays for a window of it at each
step (:mod:`sabench.sensing`). :class:`ScanFilter` is the world's side of that bargain, run by
the runner outside the o-agent's decision timer:

- a detection reaches the o-agent only if the x-agent's **true** cell at the step it was
  **sensed** lay inside the window paid for at that step, around the o-agent's cell of that
  step. So a late detection (``env.sensing_delay``) passes through the window of its sensing
  step, not of the step it arrives at; position noise displaces only the report, never what
  the filter reads;
- the observation vector handed over (``Percept.obs``) marks only the delivered detections of
  this step: an x-agent outside the window is never in it. A blind step's vector is the static
  map (walls and obstacles, known to the o-agent from its briefing) and ``d_rel``.

``fixed`` goes through the same filter (its window is the env's square, so it drops nothing).
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

from sabench.sensing import Window
from sabench.types import Cell, ObsArray

if TYPE_CHECKING:
    from sabench.envs import GridWorldEnv


class ScanFilter:
    """The runner's filter of one episode's detections by the windows paid for.

    Args:
        env: The env (reset for the episode); its ``sensing_delay`` sets how many past windows
            are kept.
    """

    def __init__(self, env: GridWorldEnv) -> None:
        self.env = env
        self.late = env.sensing_delay > 0
        #: (window, o-agent cell) of the last ``sensing_delay + 1`` steps, the newest last.
        self.paid: deque[tuple[Window, Cell]] = deque(maxlen=env.sensing_delay + 1)

    def deliver(
        self, t: int, pos: Cell, window: Window, obs: ObsArray
    ) -> tuple[dict[int, Cell], dict[int, int], ObsArray]:
        """This step's delivery, ``window`` being the window paid for at step ``t`` around
        ``pos`` and ``obs`` the env's observation of the step.

        Returns:
            The detections delivered (index -> reported cell), their ages (empty without a
            sensing delay: every detection is of this step) and the observation vector to hand
            over (``obs`` itself where nothing was dropped).
        """
        self.paid.append((window, pos))
        env = self.env
        reported = env.observed_cells()
        if not reported:
            return reported, {}, obs
        ages = env.observed_ages()
        truth = env.observed_truth()
        paid = self.paid
        kept: dict[int, Cell] = {}
        for i, cell in reported.items():
            age = ages[i]
            if age >= len(paid):
                continue  # sensed before the episode's first window: cannot happen, drop
            w, p = paid[-1 - age]
            true = truth[i]
            if w.contains(true[0] - p[0], true[1] - p[1]):
                kept[i] = cell
        if len(kept) < len(reported):
            # Something sensed outside the paid window was dropped: rebuild the vector with
            # only what is delivered now (late detections are no current occupancy).
            obs = env.view({i: c for i, c in kept.items() if ages[i] == 0})
        return kept, ({i: ages[i] for i in kept} if self.late else {}), obs
