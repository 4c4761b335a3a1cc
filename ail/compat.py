"""The libraries' private APIs this project uses, each behind one helper here: it takes the
private path where the installed version has it (the versions of requirements.lock all do;
tests/test_compat.py checks each against its fallback) and otherwise a public way to the same
result, or, where none keeps results identical, fails in one line that says what is missing.
"""

import itertools
from pathlib import Path

import gymnasium as gym
import torch
import yaml
from hydra.core.override_parser.types import Override
from hydra.errors import HydraException
from omegaconf import OmegaConf

from ail.provenance import cpu_flags


class MissingPrivateAPI(RuntimeError):
    """A private API with no public substitute is missing from the installed version."""


def cpu_supports(feature: str) -> bool:
    """Whether this CPU has `feature` ("avx512_bf16", "amx_tile": torch's names and the
    kernel's): torch's own probe (`torch.cpu._is_<feature>_supported`), else the kernel's
    flags in /proc/cpuinfo (False where it lists none)."""
    probe = getattr(torch.cpu, f"_is_{feature}_supported", None)
    if probe is not None:
        return bool(probe())
    return feature in cpu_flags()


def lerp_(targets: list[torch.Tensor], ends: list[torch.Tensor], weight: float) -> None:
    """targets += weight * (ends - targets), in place: one foreach call (`torch._foreach_lerp_`)
    where torch has it, else tensor by tensor, the same values (torch's CPU foreach is that
    loop; both use one lerp formula)."""
    foreach = getattr(torch, "_foreach_lerp_", None)
    if foreach is not None:
        foreach(targets, ends, weight)
        return
    for target, end in zip(targets, ends, strict=True):
        target.lerp_(end, weight)


def _missing_elapsed_steps() -> MissingPrivateAPI:
    return MissingPrivateAPI(
        f"gymnasium {gym.__version__}'s TimeLimit has no _elapsed_steps, and no public way to "
        "read or set its step count: an env is saved and restored mid-episode only with "
        "requirements.lock's gymnasium"
    )


def elapsed_steps(limit: gym.wrappers.TimeLimit) -> int | None:
    """The steps of the time limit's episode so far (None before its first reset); there is
    no public reading of it: MissingPrivateAPI where it is gone."""
    try:
        return limit._elapsed_steps
    except AttributeError:
        raise _missing_elapsed_steps() from None


def set_elapsed_steps(limit: gym.wrappers.TimeLimit, steps: int | None) -> None:
    """Set what `elapsed_steps` reads, so the episode truncates where the saved one would;
    MissingPrivateAPI where it is gone (a wrong count would truncate at another step)."""
    if not hasattr(limit, "_elapsed_steps"):
        raise _missing_elapsed_steps()
    limit._elapsed_steps = steps


def offscreen_scene(renderer):
    """The scene (`mujoco.MjvScene`) of a MuJoCo env's offscreen viewer, made now with its
    render context: gymnasium's `MujocoRenderer._get_viewer`, else its public `render`,
    which makes the viewer (drawing one frame) and keeps it as `renderer.viewer`."""
    get_viewer = getattr(renderer, "_get_viewer", None)
    if get_viewer is not None:
        return get_viewer("rgb_array").scn
    renderer.render("rgb_array")
    return renderer.viewer.scn


def sweep_jobs(overrides: list[Override]) -> list[list[str]]:
    """Each job's overrides as Hydra's basic sweeper (the one `-m` runs) expands parsed
    `overrides`: its own `BasicSweeper.split_arguments` (in `hydra._internal`), else the same
    expansion through the public `Override` API, a product of the swept values in order."""
    try:
        from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    except ImportError:
        BasicSweeper = None
    split = getattr(BasicSweeper, "split_arguments", None)
    if split is not None:
        return split(overrides, max_batch_size=None)[0]
    choices: dict[str, list[str]] = {}
    for override in overrides:  # a key given twice keeps its first place, its last value
        key = override.get_key_element()
        if not override.is_sweep_override():
            choices[key] = [f"{key}={override.get_value_element_as_str()}"]
        elif override.is_discrete_sweep():
            choices[key] = [f"{key}={value}" for value in override.sweep_string_iterator()]
        else:
            raise HydraException(
                f"BasicSweeper does not support sweep type : {override.value_type.name}"
            )
    return [list(job) for job in itertools.product(*choices.values())]


def _c_yaml_loader() -> type | None:
    """OmegaConf's YAML rules (`omegaconf._utils.get_yaml_loader`: its float pattern, no
    timestamps, its constructors, no duplicate key) on PyYAML's C parser; None without either."""
    try:
        from omegaconf._utils import get_yaml_loader
    except ImportError:
        return None
    if not hasattr(yaml, "CSafeLoader"):  # PyYAML built without libyaml
        return None
    rules = get_yaml_loader()

    class Loader(yaml.CSafeLoader):
        yaml_implicit_resolvers = rules.yaml_implicit_resolvers
        yaml_constructors = rules.yaml_constructors

        def construct_mapping(self, node, deep=False):
            keys = set()
            for key, _ in node.value:
                if key.tag == yaml.resolver.BaseResolver.DEFAULT_SCALAR_TAG:
                    if key.value in keys:
                        raise yaml.constructor.ConstructorError(
                            "while constructing a mapping", node.start_mark,
                            f"found duplicate key {key.value}", key.start_mark,
                        )  # fmt: skip
                    keys.add(key.value)
            return super().construct_mapping(node, deep=deep)

    return Loader


_YAML_LOADER = _c_yaml_loader()


def load_yaml_config(path: Path) -> dict:
    """A saved config.yaml as plain containers, as `OmegaConf.to_container(OmegaConf.load(path),
    resolve=False)` reads it, ~17x faster (measured on the record's 308 config.yaml): PyYAML's
    C parser with OmegaConf's rules (its private `get_yaml_loader`), else (or for a file that
    is not a mapping) OmegaConf itself."""
    if _YAML_LOADER is not None:
        read = yaml.load(Path(path).read_text(encoding="utf-8"), Loader=_YAML_LOADER)
        if isinstance(read, dict):
            return read
    return OmegaConf.to_container(OmegaConf.load(path), resolve=False)  # or its error
