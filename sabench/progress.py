"""Plain progress lines for long work when stderr is not a terminal (a log, CI).

On a terminal the trainers show a progress bar (tqdm, SB3's own). Without one a bar is noise
and is hidden, and a model trained on demand (a DQN of a new flow or radius, a GRU of other
settings, a calibration) would print nothing for minutes: :class:`ProgressLines` writes one line
now and then instead, with the work done of the total and the seconds elapsed::

    sabench: train dqn radius 3: 20,000/100,000 steps (20%), 31 s
    sabench: train dqn radius 3: done, 100,000/100,000 steps in 152 s

A line is written when both :data:`EVERY_FRACTION` of the total and :data:`EVERY_SECONDS` have
passed since the last one (whichever is rarer), and a last one when the work ends. Only the
standard library is imported here.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

#: At least this fraction of the total between two lines.
EVERY_FRACTION = 0.1
#: At least these seconds between two lines.
EVERY_SECONDS = 15.0


def _is_terminal(stream: TextIO) -> bool:
    isatty = getattr(stream, "isatty", None)
    return bool(isatty and isatty())


class ProgressLines:
    """Progress of one piece of work as plain lines on stderr, when stderr is no terminal.

    Attributes:
        what: What is done, as the lines name it (``train gru``).
        total: Units of work in all (at least 1).
        unit: Their name, plural (``epochs``, ``steps``, ``trajectories``).
        enabled: Whether lines are written: asked for, and stderr (at construction) is not a
            terminal, which shows a bar instead.
    """

    def __init__(self, what: str, total: int, unit: str, enabled: bool = True) -> None:
        self.what = what
        self.total = max(int(total), 1)
        self.unit = unit
        self.enabled = enabled and not _is_terminal(sys.stderr)
        self._start = self._last_time = time.monotonic()
        self._last_done = 0
        #: The work done that makes the next line due (cheap to compare at every step).
        self._next_done = self._step()

    def _step(self) -> int:
        return self._last_done + max(1, int(EVERY_FRACTION * self.total))

    def update(self, done: int) -> None:
        """Note that ``done`` units are done; write a line if one is due.

        Costs one integer comparison when none is due by the count (called at every step of an
        SB3 training).
        """
        if done < self._next_done or not self.enabled:
            return
        now = time.monotonic()
        if now - self._last_time < EVERY_SECONDS:
            return
        self._last_time, self._last_done = now, done
        self._next_done = self._step()
        share = 100.0 * done / self.total
        self._say(f"{done:,}/{self.total:,} {self.unit} ({share:.0f}%), {now - self._start:.0f} s")

    def close(self, done: int, note: str = "") -> None:
        """The last line: ``done`` units of the total, the seconds in all, and ``note``."""
        if not self.enabled:
            return
        elapsed = time.monotonic() - self._start
        tail = f" ({note})" if note else ""
        self._say(f"done, {done:,}/{self.total:,} {self.unit} in {elapsed:.0f} s{tail}")

    def _say(self, text: str) -> None:
        print(f"sabench: {self.what}: {text}", file=sys.stderr, flush=True)
