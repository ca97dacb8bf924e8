"""The env under Gymnasium's and stable-baselines3's checkers, its renderings and its arguments."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sabench
from sabench.envs import render
from sabench.envs.grid import GridWorldEnv
from sabench.errors import ConfigError

SIZES_RADII = [(8, 0), (8, 1), (8, 3), (8, 7), (8, 12)]


def test_registered_and_made():
    assert sabench.ENV_ID == "sabench/GridWorld-v0"
    assert sabench.ENV_ID in gym.registry
    env = gym.make(sabench.ENV_ID, size=9, radius=2, n_xagents=2)
    inner = env.unwrapped
    assert isinstance(inner, GridWorldEnv)
    assert (inner.size, inner.radius, inner.n_xagents) == (9, 2, 2)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (27,)
    env.step(env.action_space.sample())
    env.close()


@pytest.mark.parametrize(("size", "radius"), SIZES_RADII)
def test_gymnasium_checker(size, radius):
    env = gym.make(sabench.ENV_ID, size=size, radius=radius)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env.unwrapped)


@pytest.mark.parametrize(("size", "radius"), SIZES_RADII)
def test_sb3_checker(size, radius):
    env = gym.make(sabench.ENV_ID, size=size, radius=radius)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(env, warn=True)
        sb3_check_env(env.unwrapped, warn=True)


@pytest.mark.parametrize("mode", ["rgb_array", "ansi"])
def test_checkers_with_render_modes(mode):
    env = gym.make(sabench.ENV_ID, size=8, radius=2, render_mode=mode)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env.unwrapped)
        sb3_check_env(env, warn=True)


# ------------------------------------------------------------------ rendering
ANSI_ROWS = [
    "X::::#",
    ":*:::.",
    "::O#x.",
    ":::::.",
    "#::::.",
    ".G..x.",
]


def hand_built(place, grid, mode):
    """o-agent (2,2), radius 2; x-agent 0 hidden behind (2,3), 1 seen at (0,0), 2 outside."""
    env = GridWorldEnv(size=6, radius=2, obstacle_density=0.0, n_xagents=3, render_mode=mode)
    env.reset(seed=0)
    obstacles = grid(".....#", "......", "...#..", "......", "#.....", "......")
    place(env, obstacles, (2, 2), (5, 1), [(2, 4), (0, 0), (5, 4)], epsilon=0.0)
    assert dict(env.visible_xagents) == {1: (0, 0)}
    return env


def test_ansi_marks_every_cell(place, grid):
    env = hand_built(place, grid, "ansi")
    text = env.render()
    assert isinstance(text, str)
    lines = text.rstrip("\n").split("\n")
    assert len(lines) == env.size + 1
    assert lines[:-1] == ANSI_ROWS
    legend = lines[-1]
    assert legend.startswith("step 0")
    drawn = {mark for row in ANSI_ROWS for mark in row}
    assert drawn == {mark for mark, _, _ in render.LEGEND}  # every mark drawn has a name
    for mark, _, name in render.LEGEND:
        assert f"  {mark} {name}" in legend


def test_ansi_on_a_drawn_map():
    env = GridWorldEnv(size=10, radius=2, n_xagents=2, render_mode="ansi")
    env.reset(seed=4)
    env.step(0)
    rows = env.render().rstrip("\n").split("\n")[:-1]
    assert len(rows) == 10 and all(len(row) == 10 for row in rows)
    r, c = env.agent_pos
    assert rows[r][c] == "O"
    assert sum(row.count("O") for row in rows) == 1
    for i, j in zip(*np.nonzero(env.obstacles), strict=True):
        assert rows[i][j] == "#"
    for k, (i, j) in enumerate(env.xagent_pos):
        if (i, j) != (r, c):
            assert rows[i][j] == ("X" if k in env.visible_xagents else "x")


def test_rgb_array_colours_match_the_ansi_marks(place, grid):
    env = hand_built(place, grid, "rgb_array")
    shown = env.render()
    image = render.rgb(env, legend=False)
    # the env's picture is the grid with the legend strip under it
    assert isinstance(shown, np.ndarray) and shown.dtype == np.uint8 and shown.shape[2] == 3
    h, w, _ = image.shape
    assert shown.shape == (h + render.legend_height(w), w, 3)
    assert (shown[:h] == image).all()
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    assert h == w and h % env.size == 0 and h >= env.size
    px = h // env.size
    centres = image[px // 2 :: px, px // 2 :: px]
    assert centres.shape == (6, 6, 3)
    colour_of: dict[str, tuple[int, ...]] = {}
    for i, row in enumerate(ANSI_ROWS):
        for j, mark in enumerate(row):
            colour = tuple(int(v) for v in centres[i, j])
            assert colour_of.setdefault(mark, colour) == colour, (mark, i, j)
    # eight kinds of cell (O G X x # * : .), eight different colours
    assert len(colour_of) == 8
    assert len(set(colour_of.values())) == 8
    # the legend's swatches are those colours, one for each mark
    assert {mark: colour for mark, colour, _ in render.LEGEND} == colour_of
    strip = shown[h:]
    for _, colour, _ in render.LEGEND:
        assert (strip == np.array(colour, dtype=np.uint8)).all(axis=2).sum() >= 36, colour


def test_render_none_without_mode():
    env = GridWorldEnv(size=5)
    env.reset(seed=0)
    assert env.render() is None


# ------------------------------------------------------------------ bad arguments
@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"size": 1}, "size"),
        ({"size": 2.5}, "size"),
        ({"radius": -1}, "radius"),
        ({"radius": True}, "radius"),
        ({"obstacle_density": 1.5}, "obstacle_density"),
        ({"obstacle_density": -0.1}, "obstacle_density"),
        ({"obstacle_density": 1.0}, "obstacle_density"),
        ({"epsilon": 2}, "epsilon"),
        ({"epsilon": -0.5}, "epsilon"),
        ({"xagent_policy": "nope"}, "xagent_policy"),
        ({"n_xagents": -1}, "n_xagents"),
        ({"max_steps": 0}, "max_steps"),
        ({"render_mode": "human"}, "render_mode"),
        ({"size": 2, "obstacle_density": 0.5}, "obstacle_density"),
    ],
)
def test_bad_arguments_raise_config_error(kwargs, key):
    with pytest.raises(ConfigError, match=f"'{key}'"):
        GridWorldEnv(**kwargs)
    if key != "render_mode":  # gym.make itself handles 'human' (with a warning) first
        with pytest.raises(ConfigError, match=f"'{key}'"):
            gym.make(sabench.ENV_ID, **kwargs)


def test_config_error_is_a_value_error():
    with pytest.raises(ValueError, match="'size'"):
        GridWorldEnv(size=1)
