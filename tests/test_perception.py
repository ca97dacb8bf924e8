"""Shared perception's reach: a receiver at Chebyshev distance exactly ``range`` receives, one
at ``range + 1`` does not, diagonals included, for detections and for tracks alike."""

from __future__ import annotations

import pytest

from sabench.perception import SharedPerceptionConfig, pool, pool_tracks

N_X = 1  # one x-agent: percept index 0; o-agent j is index 1 + j
REACH = 3


def _cells(offset: tuple[int, int]) -> list[tuple[int, int]]:
    """The sender at (10, 10) and one receiver at ``offset`` from it."""
    return [(10, 10), (10 + offset[0], 10 + offset[1])]


# Every offset of Chebyshev norm REACH (receives) and REACH + 1 (does not), diagonals included.
EDGE = [(REACH, 0), (0, -REACH), (REACH, REACH), (-REACH, REACH), (REACH, -2), (-1, -REACH)]
BEYOND = [(REACH + 1, 0), (0, REACH + 1), (REACH + 1, REACH + 1), (-REACH - 1, 2), (2, -REACH - 1)]


@pytest.mark.parametrize("offset", EDGE + BEYOND)
def test_detections_reach_exactly_range(offset: tuple[int, int]) -> None:
    cells = _cells(offset)
    seen = [{0: (5, 5)}, {}]  # the sender sees the x-agent; the receiver sees nothing
    out, sent, new = pool(seen, cells, N_X, REACH, None)
    inside = offset in EDGE
    assert (out[1] == {0: (5, 5)}) is inside
    assert new == [0, int(inside)]
    assert sent[0] == (((0, (5, 5)),) if inside else ())


@pytest.mark.parametrize("offset", EDGE + BEYOND)
def test_tracks_reach_exactly_range(offset: tuple[int, int]) -> None:
    cells = _cells(offset)
    held = [{0: ((5, 5), 2)}, {}]  # the sender's track of the x-agent, 2 steps old
    out, _sent, new = pool_tracks(held, cells, N_X, REACH, None)
    inside = offset in EDGE
    assert (out[1] == {0: ((5, 5), 2)}) is inside
    assert new == [0, int(inside)]


def test_each_receiver_gets_the_others_cells_not_its_own() -> None:
    # Three o-agents in a row, each seeing the other two: the middle one tells each end about
    # the other end, never about the receiver itself.
    cells = [(0, 0), (0, 2), (0, 4)]
    seen = [{2: (0, 2)}, {1: (0, 0), 3: (0, 4)}, {2: (0, 2)}]
    out, _, new = pool(seen, cells, N_X, 2, None)
    assert out[0] == {2: (0, 2), 3: (0, 4)}
    assert out[2] == {2: (0, 2), 1: (0, 0)}
    assert out[1] == {1: (0, 0), 3: (0, 4)}  # both ends' news is its own cell only
    assert new == [1, 0, 1]


def test_the_share_column_says_what_is_sent() -> None:
    assert SharedPerceptionConfig(share="tracks").params()["perception_share"] == "tracks"
    assert SharedPerceptionConfig().params()["perception_share"] == "detections"
