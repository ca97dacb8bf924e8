"""Composition of every config option, and the one-line errors for bad input."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from sabench import models
from sabench.config import RunConfig, flow_settings, register_configs, to_run_config
from sabench.controllers import CONTROLLERS, SituationalAgent
from sabench.errors import ConfigError
from sabench.estimators import ESTIMATORS
from sabench.preflight import CONF_DIR, preflight, split_argv


@pytest.fixture(scope="module", autouse=True)
def _store() -> None:
    register_configs()


def _compose(*overrides: str) -> RunConfig:
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        return to_run_config(compose("config", overrides=list(overrides)))


#: The end-to-end learned policies (estimator=none only) and a tiny training of each.
END_TO_END: dict[str, list[str]] = {
    "ppo_team": [
        "controller.train.total_timesteps=256",
        "controller.train.n_steps=32",
        "controller.train.batch_size=64",
        "controller.train.n_envs=2",
        "controller.train.eval_freq=0",
        "controller.train.eval_episodes=1",
        "controller.env.size=8",
        "controller.env.n_xagents=2",
        "controller.env.n_oagents=2",
    ],
    "recurrent_ppo": [
        "controller.train.total_timesteps=128",
        "controller.train.n_envs=2",
        "controller.train.n_steps=32",
        "controller.train.batch_size=32",
        "controller.train.n_epochs=1",
        "controller.train.eval_freq=64",
        "controller.train.eval_episodes=1",
        "controller.env.size=8",
    ],
}


@pytest.mark.parametrize("controller", sorted(CONTROLLERS))
@pytest.mark.parametrize("estimator", sorted(ESTIMATORS))
def test_every_option_composes_and_builds(
    controller: str, estimator: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(models, "TRAINED_MODELS", tmp_path)  # what is trained here stays here
    extra = []
    if controller == "dqn" and estimator != "gru":
        # The committed DQN models are the GRU flow's: for another flow a tiny one is trained,
        # inside that flow, so that building is tested too.
        extra = [
            "controller.train.total_timesteps=200",
            "controller.train.learning_starts=50",
            "controller.train.eval_freq=100",
            "controller.train.eval_episodes=1",
            "controller.env.size=8",
        ]
    if controller in END_TO_END:
        if estimator != "none":  # it uses no beliefs: refused before anything is built
            with pytest.raises(ConfigError, match="estimator"):
                _compose(f"controller={controller}", f"estimator={estimator}", "size=8", "radius=2")
            return
        # No committed model at radius 2: a tiny one is trained, so that building is tested too.
        extra = END_TO_END[controller]
    cfg = _compose(
        f"controller={controller}", f"estimator={estimator}", "size=8", "radius=2", *extra
    )
    assert isinstance(cfg.controller, CONTROLLERS[controller])
    assert isinstance(cfg.estimator, ESTIMATORS[estimator])
    env = cfg.env.build(cfg.size, cfg.radius)
    agent = SituationalAgent(
        cfg.controller.build(cfg.radius, flow_settings(cfg)), cfg.estimator.build(), 7
    )
    obs, _ = env.reset(seed=0)
    assert obs.shape == ((2 * 2 + 1) ** 2 + 2,)
    assert agent.controller.name == controller


def test_yaml_options_match_registries() -> None:
    """Every registry key has its YAML file and every YAML file is registered."""
    from sabench.perception import PERCEPTION

    pairs = (("controller", CONTROLLERS), ("estimator", ESTIMATORS), ("perception", PERCEPTION))
    for group, registry in pairs:
        files = {p.stem for p in (CONF_DIR / group).glob("*.yaml")}
        assert files == set(registry), group


def test_defaults_are_the_spec_defaults() -> None:
    cfg = _compose()
    assert (cfg.env.obstacle_density, cfg.env.n_xagents, cfg.env.epsilon) == (0.1, 1, 0.1)
    assert cfg.env.max_steps is None
    assert cfg.env.build(cfg.size, cfg.radius).max_steps == 4 * cfg.size
    assert cfg.env.reward_collision == 10.0  # the paper's chi


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["radius=-1"], "'radius' must be >= 0 (got -1)"),
        (["size=1"], "'size' must be >= 2"),
        (["episodes=0"], "'episodes' must be >= 1 (got 0)"),
        (["env.obstacle_density=1.5"], "'env.obstacle_density' must be in [0, 1) (got 1.5)"),
        (["obstacle_density=1.5"], "did you mean 'env.obstacle_density'"),
        (
            ["controller=foo"],
            "'controller' must be one of ['dijkstra', 'dqn', 'game', 'ppo_team', "
            "'recurrent_ppo'] (got 'foo')",
        ),
        (["radiuss=3"], "unknown key 'radiuss'"),
        (["radius=abc"], "bad value for 'radius'"),
        (["-m", "radius=0,3,-1"], "'radius' must be >= 0 (got -1) (job radius=-1)"),
        (["radius=0,3"], "add -m"),
        (["env.epsilon=2"], "'env.epsilon' must be in [0, 1] (got 2.0)"),
        (
            ["controller=dijkstra", "controller.chi=5"],
            "'controller.chi' (in 'controller.chi=5') is a key of controller=game, not of "
            "controller=dijkstra; choose that option (controller=game controller.chi=5)",
        ),
        (
            ["-m", "sensing=risk,heading", "sensing.shape=square"],
            "write it as a sweep of one value, 'sensing.shape=choice(square)'",
        ),
    ],
)
def test_bad_input_is_one_clear_line(argv: list[str], needle: str) -> None:
    with pytest.raises(ConfigError) as info:
        preflight(argv)
    message = str(info.value)
    assert needle in message
    assert "\n" not in message


def test_preflight_counts_every_sweep_point() -> None:
    assert preflight(["-m", "radius=0,3,7", "size=8,10"]) == 6
    assert preflight(["size=8"]) == 1
    assert preflight(["-m", "sensing=risk,heading", "sensing.shape=choice(square)"]) == 2


def test_help_and_cfg_are_not_runs() -> None:
    assert split_argv(["--help"]) is None
    assert split_argv(["--cfg", "job"]) is None
    assert split_argv(["-m", "radius=1", "-cn", "config"]) == (True, "config", ["radius=1"])


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["+foo=1"], "adds a key sabench does not read"),
        (["trust_horizon=15", "estimator=kalman", "estimator.horizon=3"], "'trust_horizon'"),
        (["estimator=kalman", "estimator.process_var=inf"], "finite"),
        (["controller=game", "controller.chi=inf"], "finite"),
        (["env.reward_goal=nan"], "finite"),
        (["estimator=goal", "estimator.max_gap=-1"], "'estimator.max_gap' must be >= 0"),
        (["estimator=gru", "estimator.data.detect_prob=[1.0,0]"], "'estimator.data.detect_prob'"),
        (["task=horizon", "horizon_study.scan_every=0"], "'horizon_study.scan_every' must be"),
        (["task=horizon", "horizon_study.detect_prob=1.5"], "'horizon_study.detect_prob'"),
        (["regime=periodic_k3"], "'regime' must be one of"),
        (
            ["estimator=gru", "estimator.hidden=7", "estimator.train_if_missing=false"],
            "no saved gru model",
        ),
    ],
)
def test_more_bad_input_before_any_job(argv: list[str], needle: str) -> None:
    with pytest.raises(ConfigError, match=needle.replace("+", r"\+")):
        preflight(argv)


def test_a_job_folder_of_another_config_is_refused_before_hydra_writes(tmp_path: Path) -> None:
    from tests.helpers import run_tiny

    run_tiny(tmp_path / "old" / "radius=1")  # the tiny config, not the defaults
    with pytest.raises(ConfigError, match=r"radius=1 holds a complete job of another config"):
        preflight(["-m", "radius=1,2", f"hydra.sweep.dir={tmp_path / 'old'}"])
    with pytest.raises(ConfigError, match="another config"):
        preflight([f"hydra.run.dir='{tmp_path / 'old' / 'radius=1'}'"])
    assert preflight([f"hydra.run.dir={tmp_path / 'new'}"]) == 1
    # Other jobs of the same sweep folder are no obstacle.
    assert preflight(["-m", "radius=2,3", f"hydra.sweep.dir={tmp_path / 'old'}"]) == 2


def test_presets_are_sweeps_named_after_the_command() -> None:
    from sabench.preflight import plan

    fig5 = plan(["experiment=paper_fig5"])
    assert fig5 is not None and fig5.multirun  # hydra.mode: MULTIRUN, no -m needed
    assert len(fig5.points) == 3 * 18
    assert str(fig5.folder) == "outputs/multirun/experiment=paper_fig5"
    sizes = sorted({int(o.split("=")[1]) for p in fig5.points for o in p if o.startswith("size=")})
    assert sizes == list(range(15, 101, 5))
    # A key on the command line replaces the preset's sweep of it.
    narrowed = plan(["experiment=paper_fig4", "-m", "radius=0,7", "size=20"])
    assert narrowed is not None and len(narrowed.points) == 2 * 2
    assert narrowed.job_dirs[0].name == "controller=dqn,experiment=paper_fig4,radius=0,size=20"


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["experiment=paper_fig9"], "'experiment' must be one of"),
        (["experiment=paper_fig4,paper_fig5"], "run one experiment at a time"),
        (["experiment=paper_fig5", "episodes=0"], "'episodes' must be"),
    ],
)
def test_bad_presets_are_refused(argv: list[str], needle: str) -> None:
    with pytest.raises(ConfigError, match=needle):
        preflight(argv)


def test_help_lists_the_options_a_user_picks() -> None:
    from sabench.usage import help_text

    text = help_text(["controller=dqn"])
    assert "base_" not in text
    assert "controller: dijkstra, dqn, game" in text and "sensing: diamond, fixed" in text
    assert "name: dqn" in text  # the config this command line composes


def test_a_reused_sweep_folder_is_noted(tmp_path: Path) -> None:
    from sabench.sweeps import other_sweep_note

    (tmp_path / "multirun.yaml").write_text("hydra:\n  overrides:\n    task:\n    - radius=0,3\n")
    assert other_sweep_note(tmp_path, ["radius=0,3"]) is None
    note = other_sweep_note(tmp_path, ["radius=0,3", "size=20"])
    assert note is not None and "holds the sweep of another command line (radius=0,3)" in note
    assert other_sweep_note(tmp_path / "new", ["radius=1"]) is None


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["foo=1"],
            "unknown key 'foo' (in 'foo=1'); `python -m sabench.run --help` lists every "
            "key and group",
        ),
        (
            ["radiuss=3"],
            "unknown key 'radiuss' (in 'radiuss=3'); did you mean 'radius'? "
            "(`python -m sabench.run --help` lists every key and group)",
        ),
        (
            ["controller=gam"],
            "'controller' must be one of ['dijkstra', 'dqn', 'game', 'ppo_team', "
            "'recurrent_ppo'] (got 'gam'); "
            "did you mean 'game'?",
        ),
        (["experiment=fig5"], "(got 'fig5'); did you mean 'paper_fig5'?"),
        (
            ["controller=mine"],
            "'controller' must be one of ['dijkstra', 'dqn', 'game', 'ppo_team', "
            "'recurrent_ppo'] (got "
            "'mine'); an option of your own needs its config folder on the search path, "
            "hydra.searchpath=[file://$PWD/myconf] with myconf/controller/mine.yaml (docs/guide.md "
            '"Your own method")',
        ),
        (["estimator=mine"], "with myconf/estimator/mine.yaml"),
        (["-m", "controller=game,mine"], "with myconf/controller/mine.yaml"),
        (
            ["estimater=gru"],
            "unknown key 'estimater' (in 'estimater=gru'); did you mean 'estimator'?",
        ),
        (
            ["-m", "radius=0,-3", "episodes=5", "hydra.sweep.dir=/tmp/sabench-never"],
            "'radius' must be >= 0 (got -3) (job radius=-3,episodes=5)",
        ),
    ],
)
def test_an_unknown_key_or_option_says_where_to_look(argv: list[str], message: str) -> None:
    with pytest.raises(ConfigError) as info:
        preflight(argv)
    assert message in str(info.value)
    if "did you mean" in message:
        assert "searchpath" not in str(info.value)


def test_an_own_option_missing_from_the_search_path_names_the_folders(tmp_path: Path) -> None:
    (tmp_path / "controller").mkdir()
    (tmp_path / "controller" / "other.yaml").write_text("name: other\n")
    with pytest.raises(ConfigError) as info:
        preflight([f"hydra.searchpath=[file://{tmp_path}]", "controller=mine"])
    assert str(info.value).endswith(
        f"(got 'mine'); no folder of hydra.searchpath ({tmp_path}) has controller/mine.yaml"
    )


@pytest.mark.parametrize(
    "choice",
    [f"controller={c}" for c in sorted(CONTROLLERS)] + [f"estimator={e}" for e in ESTIMATORS],
)
def test_help_lists_every_key_and_group(choice: str) -> None:
    """What the unknown key's message promises: the help names every group's options and
    every key of the config the command line composes."""
    from omegaconf import DictConfig, OmegaConf

    from sabench.sweeps import group_options
    from sabench.usage import help_text

    text = help_text([choice])
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        groups = group_options()
        cfg = compose("config", overrides=[choice])
    for group, options in groups.items():
        assert f"{group}: {', '.join(options)}" in text

    def leaves(node: DictConfig, indent: str = "") -> list[str]:
        out = []
        for key in node:
            child = node._get_node(key)
            out.append(f"\n{indent}{key}:")
            if isinstance(child, DictConfig):
                out += leaves(child, indent + "  ")
        return out

    assert isinstance(cfg, DictConfig) and OmegaConf.select(cfg, "controller.name")
    missing = [k for k in leaves(cfg) if k not in text]
    assert not missing
    assert "controller=dqn --help" in text
