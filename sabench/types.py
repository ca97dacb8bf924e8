"""Type aliases shared across sabench."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

#: A grid cell as ``(row, col)``; row 0 is the top row (docs/model.md, "World").
Cell = tuple[int, int]
#: A boolean array of shape ``(size, size)``.
BoolGrid = npt.NDArray[np.bool_]
#: A float32 observation vector of shape ``((2r+1)**2 + 2,)``.
ObsArray = npt.NDArray[np.float32]
#: An int array.
IntArray = npt.NDArray[np.int64]

#: Action ids of the paper (Sec. III-C): 0 up, 1 left, 2 down, 3 right.
ACTION_NAMES: tuple[str, ...] = ("up", "left", "down", "right")
#: ``(d_row, d_col)`` per action id.
MOVES: tuple[Cell, ...] = ((-1, 0), (0, -1), (1, 0), (0, 1))
#: The o-agent's opt-in fifth action (``env.stay_action=true``, POGEMA's idle action): keep its
#: cell. x-agents never take it; with the key off (the paper's runs) no one can.
STAY: int = 4
#: ``(d_row, d_col)`` per o-agent action id with the stay action: :data:`MOVES`, then ``(0, 0)``.
MOVES_WITH_STAY: tuple[Cell, ...] = (*MOVES, (0, 0))


def oagent_moves(stay_action: bool) -> tuple[Cell, ...]:
    """The o-agent's ``(d_row, d_col)`` per action id: four moves, or five with stay."""
    return MOVES_WITH_STAY if stay_action else MOVES


#: Settings of an option that say where its model is, not what it is: left out of every key
#: built from the option's settings (a decision flow's, a calibration's).
MODEL_LOCATION_KEYS: tuple[str, ...] = ("model_dir", "train_if_missing", "model")
#: Settings left out of every key built from an option's settings: where its model is, and
#: ``track_oagents`` (which agents an estimator is handed, not what it is).
KEY_NEUTRAL_KEYS: tuple[str, ...] = (*MODEL_LOCATION_KEYS, "track_oagents")
