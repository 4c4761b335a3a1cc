"""`ail.compat`: each private API of the installed (locked) libraries gives what its helper's
fallback gives with the private API taken away, or the helper says in one line what is gone."""

import math
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException

from ail import PROJECT_ROOT, compat
from ail.envs import Collector, env_state, load_env_state, make_resumable_env
from ail.sweep import list_jobs
from tests.conftest import make_cfg

SWEEPER_MODULE = "hydra._internal.core_plugins.basic_sweeper"


def without_private_sweeper(monkeypatch) -> None:
    assert hasattr(sys.modules[SWEEPER_MODULE].BasicSweeper, "split_arguments")  # locked Hydra's
    monkeypatch.setitem(sys.modules, SWEEPER_MODULE, None)  # its import now fails


@pytest.mark.parametrize("feature", ["avx512_bf16", "amx_tile"])
def test_cpu_features_read_from_the_kernel_are_torchs(feature, monkeypatch):
    private = compat.cpu_supports(feature)
    monkeypatch.delattr(torch.cpu, f"_is_{feature}_supported")
    assert compat.cpu_supports(feature) == private
    # the fallback reads the kernel's flags, whatever this machine has
    monkeypatch.setattr(compat, "cpu_flags", lambda: ["avx2", feature])
    assert compat.cpu_supports(feature)
    monkeypatch.setattr(compat, "cpu_flags", lambda: ["avx2"])
    assert not compat.cpu_supports(feature)


def test_lerp_tensor_by_tensor_is_bitwise_the_foreach_lerp(monkeypatch):
    generator = torch.Generator().manual_seed(0)
    shapes = [(3, 11, 256), (3, 1, 256), (3, 256, 256), (3, 256, 1), (3, 1, 1)]  # TD3's layers
    targets = [torch.randn(s, generator=generator) for s in shapes]
    ends = [torch.randn(s, generator=generator) for s in shapes]
    private = [t.clone() for t in targets]
    compat.lerp_(private, ends, 0.005)
    monkeypatch.delattr(torch, "_foreach_lerp_")
    fallback = [t.clone() for t in targets]
    compat.lerp_(fallback, ends, 0.005)
    assert all(torch.equal(a, b) for a, b in zip(private, fallback, strict=True))
    assert not torch.equal(private[0], targets[0])


def hopper() -> gym.Env:
    return make_resumable_env(make_cfg(["env=hopper", "env.max_episode_steps=10"]).env)


def time_limit(env: gym.Env) -> gym.wrappers.TimeLimit:
    while not isinstance(env, gym.wrappers.TimeLimit):
        env = env.env
    return env


def test_the_time_limits_count_saved_and_set_truncates_where_the_saved_episode_would():
    saved, resumed = hopper(), hopper()
    saved.reset(seed=0)
    for _ in range(5):
        saved.step(saved.action_space.sample())
    assert compat.elapsed_steps(time_limit(saved)) == 5
    state = env_state(saved)
    load_env_state(resumed, state)
    assert compat.elapsed_steps(time_limit(resumed)) == 5
    left = saved.spec.max_episode_steps - 5
    truncated = [resumed.step(np.zeros(3))[3] for _ in range(left)]
    assert truncated == [False] * (left - 1) + [True]


def test_without_the_time_limits_count_an_env_is_not_saved_and_not_restored(monkeypatch):
    saved, resumed = hopper(), hopper()
    saved.reset(seed=0)
    saved.step(saved.action_space.sample())
    state = env_state(saved)

    def reset_keeping_its_count_elsewhere(self, **kwargs):  # as a later gymnasium might
        self.steps_so_far = 0
        return gym.Wrapper.reset(self, **kwargs)

    monkeypatch.setattr(gym.wrappers.TimeLimit, "reset", reset_keeping_its_count_elsewhere)
    for env in (saved, resumed):
        monkeypatch.delattr(time_limit(env), "_elapsed_steps")
    assert env_state(saved) is None  # the run keeps its segment's checkpoint instead
    collector = Collector([saved], torch.device("cpu"))
    collector.obs = np.zeros((1, 11), np.float32)
    assert collector.state_dict(0) is None
    with pytest.raises(compat.MissingPrivateAPI) as err:
        load_env_state(resumed, state)
    assert "\n" not in str(err.value) and "_elapsed_steps" in str(err.value)


class PublicRenderer:
    """A gymnasium MujocoRenderer seen through its public attributes only."""

    def __init__(self, renderer):
        self.renderer = renderer

    def render(self, render_mode):
        return self.renderer.render(render_mode)

    @property
    def viewer(self):
        return self.renderer.viewer


def test_the_offscreen_scene_made_by_rendering_draws_what_the_private_viewers_does(monkeypatch):
    import mujoco

    monkeypatch.setenv("MUJOCO_GL", "egl")
    envs = [
        gym.make("Hopper-v5", render_mode="rgb_array", camera_name="track", width=64, height=64)
        for _ in range(2)
    ]
    renderers = [env.unwrapped.mujoco_renderer for env in envs]
    assert hasattr(renderers[0], "_get_viewer")  # the locked gymnasium's private path
    scenes = [
        compat.offscreen_scene(renderers[0]),
        compat.offscreen_scene(PublicRenderer(renderers[1])),
    ]
    frames = []
    for env, renderer, scene in zip(envs, renderers, scenes, strict=True):
        assert scene is renderer.viewer.scn  # the scene the env draws with
        scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        env.reset(seed=0)
        env.action_space.seed(0)
        for _ in range(3):
            env.step(env.action_space.sample())
        frames.append(env.render())
        env.close()
    assert np.array_equal(*frames)


@pytest.mark.parametrize(
    "overrides",
    [
        ["env=hopper,walker2d", "seed=range(0,3)", "reward=sqrt"],
        ["+experiment=x", "algo=choice(gail_ppo,wgail_td3)", "~logger", "seed=0,1", "seed=2,3"],
        ["reward='a,b'", "+x=[1,2]", "y={a:1}", "z=range(3,0,-1)"],
    ],
)
def test_the_public_sweep_expansion_is_the_basic_sweepers(overrides, monkeypatch):
    parsed = OverridesParser.create().parse_overrides(overrides)
    private = compat.sweep_jobs(parsed)
    without_private_sweeper(monkeypatch)
    assert compat.sweep_jobs(parsed) == private


def test_a_sweep_the_basic_sweeper_cannot_expand_fails_with_its_message(monkeypatch):
    parsed = OverridesParser.create().parse_overrides(["seed=interval(0,1)"])
    with pytest.raises(HydraException) as private:
        compat.sweep_jobs(parsed)
    without_private_sweeper(monkeypatch)
    with pytest.raises(HydraException) as fallback:
        compat.sweep_jobs(parsed)
    assert str(fallback.value) == str(private.value)


def test_a_presets_jobs_are_the_same_through_the_public_expansion(monkeypatch):
    private = list_jobs(["+experiment=table1"])
    without_private_sweeper(monkeypatch)
    assert list_jobs(["+experiment=table1"]) == private and len(private) == 240


YAML_CASES = {
    "floats": "a: 1e-3\nb: 1.5E+2\nc: .5\nd: -.inf\ne: 3.\nf: 1_000.5\ng: '1e-3'\n",
    "no timestamps": "day: 2026-12-24\nwhen: 2026-12-24 10:00:00\n",
    "scalars": "i: 7\nj: -0x1F\nyes_: yes\nno_: off\nnone: null\ntilde: ~\ns: ${env.name}\n",
    "nesting": "env:\n  name: hopper\n  kwargs: {a: 1, b: [1, 2.5e-4, x]}\nlist: [[1], {k: v}]\n",
    "int keys": "1: one\n2.5: two\ntrue: t\n",
    "not a mapping": "[1, 2, {a: 1e-3}]\n",
    "empty": "",
    "a path": "p: !!python/object/apply:pathlib.PosixPath [/tmp, x]\n",
}


def read_both_ways(path, monkeypatch):
    fast = compat.load_yaml_config(path)
    with monkeypatch.context() as patch:
        patch.setattr(compat, "_YAML_LOADER", None)
        return fast, compat.load_yaml_config(path)


@pytest.mark.parametrize("case", YAML_CASES)
def test_a_config_yaml_reads_as_omegaconf_reads_it(case, tmp_path, monkeypatch):
    path = tmp_path / "config.yaml"
    path.write_text(YAML_CASES[case])
    assert compat._YAML_LOADER is not None  # requirements.lock's PyYAML has its C parser
    fast, fallback = read_both_ways(path, monkeypatch)
    assert fast == fallback and type(fast) is type(fallback)
    if case == "floats":
        assert fast["a"] == 0.001 and fast["g"] == "1e-3" and math.isinf(fast["d"])
    if case == "no timestamps":
        assert fast == {"day": "2026-12-24", "when": "2026-12-24 10:00:00"}


def test_every_committed_config_yaml_reads_as_omegaconf_reads_it(monkeypatch):
    configs = sorted((PROJECT_ROOT / "multirun").glob("**/config.yaml"))
    assert len(configs) > 100
    for path in configs:
        fast, fallback = read_both_ways(path, monkeypatch)
        assert fast == fallback, path


def test_a_config_yaml_with_a_key_twice_fails_as_omegaconfs_does(tmp_path, monkeypatch):
    path = tmp_path / "config.yaml"
    path.write_text("seed: 0\nenv:\n  name: hopper\n  name: ant\n")
    with pytest.raises(yaml.constructor.ConstructorError, match="found duplicate key name"):
        compat.load_yaml_config(path)
    monkeypatch.setattr(compat, "_YAML_LOADER", None)
    with pytest.raises(yaml.constructor.ConstructorError, match="found duplicate key name"):
        compat.load_yaml_config(path)
