import itertools

import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException, MissingConfigException
from omegaconf import OmegaConf

from ail import CONF_DIR
from ail.config import differing_keys, lengthens
from ail.envs import make_env, recorded_features
from ail.metrics import algo_name
from ail.rewards import SHAPES
from tests.conftest import make_cfg

ALGOS = sorted(p.stem for p in (CONF_DIR / "algo").glob("*.yaml"))
REWARDS = sorted(p.stem for p in (CONF_DIR / "reward").glob("*.yaml"))
ENVS = sorted(p.stem for p in (CONF_DIR / "env").glob("*.yaml"))
EXPERTS = [1, 5, 10, 20]


def test_the_groups_hold_the_papers_options():
    """The paper's options are all there; a user's own (a reward shape added as a YAML file,
    as the README shows) may sit beside them."""
    assert {"gail_ppo", "gail_td3", "wgail_ppo", "wgail_td3"} <= set(ALGOS)
    assert set(SHAPES) | {"env"} <= set(REWARDS)
    assert {"ant", "ant_without_contact_forces", "bipedalwalker", "halfcheetah", "hopper",
            "reacher", "walker2d"} <= set(ENVS)  # fmt: skip


def pairwise_rows() -> list[tuple]:
    """Option rows in which every pair of options of two groups meets: each (reward, env) once,
    the algo and the expert count cycling against them."""
    return [
        (ALGOS[(r + e) % len(ALGOS)], reward, env, EXPERTS[(r + e // 2) % len(EXPERTS)])
        for r, reward in enumerate(REWARDS) for e, env in enumerate(ENVS)
    ]  # fmt: skip


def test_every_pair_of_options_composes():
    """The groups' interpolations join two groups at a time (e.g. total_steps from the rl and
    the env): every pair of options composing covers them at a quarter of the full product."""
    rows, options = pairwise_rows(), [ALGOS, REWARDS, ENVS, EXPERTS]
    for i, j in itertools.combinations(range(4), 2):
        assert {(row[i], row[j]) for row in rows} == set(itertools.product(options[i], options[j]))
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        for algo, reward, env, experts in rows:
            overrides = [f"algo={algo}", f"reward={reward}", f"env={env}", f"experts={experts}"]
            cfg = compose("config", overrides=overrides)
            task = env.removesuffix("_without_contact_forces")  # an observation of ant's
            assert (cfg.env.name, cfg.reward.name, cfg.experts) == (task, reward, experts)
            if reward != "env":
                assert algo_name(cfg) == algo


def test_defaults_are_the_papers_main_setting():
    cfg = make_cfg()
    assert (cfg.env.name, cfg.reward.name, algo_name(cfg)) == ("hopper", "positive_log", "gail_ppo")
    assert cfg.experts == 5
    assert (cfg.eval.interval, cfg.eval.episodes, cfg.device) == (2000, 5, "cpu")
    assert cfg.rl.rollout_steps == 2048 and cfg.discriminator.hidden_sizes == [100, 100]


def test_command_line_groups_win_over_the_algo_preset():
    cfg = make_cfg(["algo=wgail_td3", "discriminator=gan"])
    assert (cfg.discriminator.name, cfg.rl.name) == ("gan", "td3")
    assert algo_name(cfg) == "gail_td3"


@pytest.mark.parametrize("override", ["totl_steps=5", "rl.lrr=3", "env.idd=x"])
def test_misspelled_keys_fail_at_composition(override):
    key = override.split("=")[0].split(".")[-1]
    with pytest.raises(
        ConfigCompositionException,
        match=f"Could not override '{override.split('=')[0]}'|Key '{key}' not in",
    ):
        make_cfg([override])


def test_wrong_types_fail_at_composition():
    with pytest.raises(ConfigCompositionException, match="Error merging override total_steps=many"):
        make_cfg(["total_steps=many"])


def test_unknown_option_names_the_valid_ones():
    with pytest.raises(MissingConfigException, match="sqrt"):
        make_cfg(["reward=nosuch"])


def test_a_config_saved_before_a_key_existed_ran_with_the_keys_old_value():
    saved = {"reward": {"shape": "x"}, "seed": 0}  # written before `precision` existed
    assert differing_keys(saved, {**saved, "precision": "fp32"}) == []
    assert differing_keys(saved, {**saved, "precision": "bf16"}) == ["precision"]
    assert differing_keys(saved, saved) == []  # both from before the key


def test_on_the_environments_reward_only_ppo_reads_the_observation_normalizers_steps():
    def resolved(*overrides):
        return OmegaConf.to_container(make_cfg(["reward=env", *overrides], "run"), resolve=True)

    for algo, read in (("gail_ppo", True), ("gail_td3", False)):
        saved = resolved(f"algo={algo}")
        other = resolved(f"algo={algo}", "obs_norm_steps=4096")
        assert differing_keys(saved, other) == (["obs_norm_steps"] if read else [])
        assert differing_keys(saved, resolved(f"algo={algo}", "discriminator.lr=1e-3")) == []


def test_an_env_option_that_observes_less_reads_those_columns_of_the_demonstrations():
    recorded, columns = recorded_features(make_cfg(["env=ant_without_contact_forces"]).env)
    assert (recorded, columns) == (105, list(range(27)))  # cfrc_ext: Ant-v5's last 78
    assert recorded_features(make_cfg(["env=ant"]).env) == (105, None)
    rewarded = make_cfg(["env=hopper", "+env.kwargs.healthy_reward=2.0"]).env
    assert recorded_features(rewarded) == (11, None)  # the same observation: all columns
    resized = make_cfg(["env=ant", "+env.kwargs.exclude_current_positions_from_observation=false"])
    with pytest.raises(ValueError, match=r"\(105 -> 107 numbers\) in a way its recorded"):
        recorded_features(resized.env)


def test_env_kwargs_reach_gym_make_and_name_a_config_of_their_own():
    cfg = make_cfg(["env=ant_without_contact_forces"])
    with make_env(cfg.env) as env:  # Ant-v5 without its 78 contact-force numbers
        assert cfg.env.id == "Ant-v5" and env.observation_space.shape == (27,)
    with make_env(make_cfg(["env=ant"]).env) as env:
        assert env.observation_space.shape == (105,)

    def resolved(*overrides):
        return OmegaConf.to_container(make_cfg(overrides, "run"), resolve=True)

    without = resolved("+experiment=reference", "env=ant_without_contact_forces")
    saved = resolved("+experiment=contact_forces")  # env=ant, as the runs before the key saved
    assert differing_keys(saved, without) == ["env.kwargs.include_cfrc_ext_in_observation"]
    del saved["env"]["kwargs"]  # a config saved before the key: it ran with none
    assert differing_keys(saved, resolved("+experiment=contact_forces")) == []


def test_only_a_budget_free_learner_runs_on_to_a_larger_budget():
    def resolved(*overrides):
        return OmegaConf.to_container(make_cfg(overrides, output_dir="run"), resolve=True)

    td3, ppo = resolved("algo=gail_td3", "total_steps=1000"), resolved("total_steps=1000")
    assert lengthens(td3, {**td3, "total_steps": 2000})
    assert not lengthens(td3, {**td3, "total_steps": 500})  # a shorter run is another run
    assert not lengthens(td3, td3)  # the same run is finished, not lengthened
    assert not lengthens(td3, {**td3, "total_steps": 2000, "seed": 1})
    # PPO's learning rate anneals over the budget: its first 1000 steps would differ
    assert not lengthens(ppo, {**ppo, "total_steps": 2000})
