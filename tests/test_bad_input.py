"""Bad input: exit code 1 and a one-line `error: ...` naming the problem, before training."""

import shutil
from pathlib import Path

import gymnasium as gym
import pytest
import torch

from ail import EXPERTS_DIR
from ail.config import EnvConfig
from ail.envs import check_env
from ail.rewards import SHAPES
from ail.train import train
from tests.commands import run_commands
from tests.conftest import fake_demonstrations, make_cfg


@pytest.fixture(scope="module")
def roots(tmp_path_factory):
    """Expert folders: good, short (10 trajectories), empty, corrupted, another task's data
    under walker2d, and the shipped ant expert as a fresh clone has it (its recorded policy not
    among the candidates)."""
    base = tmp_path_factory.mktemp("roots")
    good = base / "good"
    fake_demonstrations(good)
    fake_demonstrations(base / "short", episodes=10)
    corrupt = base / "corrupt"
    fake_demonstrations(corrupt)
    data = corrupt / "hopper" / "demonstrations.npz"
    data.write_bytes(data.read_bytes()[:-100])  # truncated
    wrong = base / "wrong"
    shutil.copytree(good / "hopper", wrong / "walker2d")
    (base / "empty").mkdir()
    shipped = base / "shipped" / "ant"
    (shipped / "training_state").mkdir(parents=True)
    shutil.copy(EXPERTS_DIR / "ant" / "metadata.json", shipped)
    shutil.copy(EXPERTS_DIR / "ant" / "training_state" / "best.pt", shipped / "training_state")
    (base / "a_file").write_text("not a folder")
    # A run interrupted after its checkpoint, to be resumed with another reward.
    interrupted = base / "interrupted"
    cfg = make_cfg(
        [f"demonstrations.root={good}", "total_steps=256", "rl.rollout_steps=256",
         "rl.minibatches=2", "eval.episodes=1", "discriminator.warmup_updates=0"],
        output_dir=interrupted,
    )  # fmt: skip
    train(cfg)
    (interrupted / "summary.json").unlink()
    return base


CASES = [
    # (command-line arguments, fragment of the one-line message)
    (["reward=nosuch"], "Could not find 'reward/nosuch' (valid: env, exp, inverse, logit"),
    (["algo=nosuch"], "(valid: gail_ppo, gail_td3, wgail_ppo, wgail_td3)"),
    (["env=nosuch"], "(valid: ant, ant_without_contact_forces, bipedalwalker, halfcheetah, hopper, reacher, walker2d)"),
    (["discriminator=lsgan"], "(valid: gan, wgan)"),
    (["rl=sac"], "(valid: ppo, td3)"),
    (["algo=gail_td3", "rl=ppo"], "In 'algo/gail_td3': ConfigKeyError raised while composing config: Key 'start_steps' not in 'PPOConfig'"),
    (["-m", "seed=0,1", "reward=prob,nosuch"], "Could not find 'reward/nosuch'"),
    (["totl_steps=5"], "Key 'totl_steps' not in 'Config'"),
    (["rl.lrr=3"], "Could not override 'rl.lrr'"),
    (["+env.kwargs.nosuch=1"], "env.kwargs do not fit Hopper-v5: "),
    (["env=ant", "+env.kwargs.exclude_current_positions_from_observation=false"], "change Ant-v5's observation (105 -> 107 numbers) in a way its recorded demonstrations cannot follow"),
    (["total_steps=0"], "total_steps must be a positive integer, got 0"),
    (["rl.lr_horizon=0"], "rl.lr_horizon must be a positive integer, got 0"),
    (["total_steps=1.5"], "Value '1.5' of type 'float' could not be converted to Integer"),
    (["eval.interval=-2000"], "eval.interval must be a positive integer, got -2000"),
    (["eval.episodes=0"], "eval.episodes must be a positive integer, got 0"),
    (["checkpoint.every_minutes=0"], "checkpoint.every_minutes must be positive or null, got 0"),
    (["discriminator.update_every=0"], "discriminator.update_every must be a positive integer, got 0"),
    (["discriminator.batch_size=0"], "discriminator.batch_size must be a positive integer, got 0"),
    (["demonstrations.subsample=0"], "demonstrations.subsample must be a positive integer, got 0"),
    (["rl.rollout_steps=0"], "rl.rollout_steps must be a positive integer, got 0"),
    (["rl.minibatches=0"], "rl.minibatches must be a positive integer, got 0"),
    (["algo=gail_td3", "rl.actor_delay=0"], "rl.actor_delay must be a positive integer, got 0"),
    (["algo=gail_td3", "rl.steps_per_batch=0"], "rl.steps_per_batch must be a positive integer, got 0"),
    (["algo=gail_td3", "rl.start_steps=-1"], "rl.start_steps must be a non-negative integer, got -1"),
    (["logger.log_every=0"], "logger.log_every must be a positive integer, got 0"),
    (["rl.lr=-1"], "rl.lr must be positive, got -1.0"),
    (["discriminator.lr=0"], "discriminator.lr must be positive, got 0.0"),
    (["algo=gail_td3", "rl.updates_per_step=0"], "rl.updates_per_step must be positive, got 0.0"),
    (["algo=gail_td3", "rl.buffer_size=10000"], "rl.buffer_size=10000 is less than rl.start_steps=20000: TD3 learns once its buffer holds that many"),
    (["demonstrations.subsample=5000", "experts=1", "demonstrations.root={good}"], "demonstrations.subsample=5000 keeps no transition of the trajectories chosen (experts=1, at most 40 steps each"),
    (["discriminator.warmup_updates=-1"], "discriminator.warmup_updates must be a non-negative integer, got -1"),
    (["seed=-1"], "seed must be an integer in [0, 4294967296), got -1"),
    (["seed=4294967296"], "seed must be an integer in [0, 4294967296), got 4294967296"),
    (["discriminator.name=lsgan"], "discriminator.name must be one of gan, wgan, got 'lsgan'"),
    (["-m", "seed=0,1", "hydra.launcher.processes=0"], "hydra.launcher.processes must be a positive integer, got 0"),
    (["-m", "seed=0,1", "hydra.launcher.size=0"], "hydra.launcher.size must be a positive integer, got 0"),
    (["--multirun", "seed=0,1", "total_steps=1024", "hydra.launcher.size=0"], "hydra.launcher.size must be a positive integer, got 0"),  # short: unchecked, it would train
    (["experts=50", "demonstrations.root={good}"], "experts must be between 1 and 20 (the trajectories recorded in {good}/hopper/demonstrations.npz), got 50"),
    (["demonstrations.root={empty}"], "record it with `python -m ail.experts record env=hopper`"),
    (["demonstrations.root={corrupt}"], "demonstrations.npz is corrupt: sha256"),
    (["env=walker2d", "demonstrations.root={wrong}"], "is for 'Hopper-v5', but the run's task is 'Walker2d-v5'"),
    # a preset's own sweep, and combinations of swept values that each pass alone
    (["-m", "+experiment=budget", "demonstrations.root={good}"], "no expert data at {good}/halfcheetah/metadata.json"),
    (["-m", "experts=5,20", "demonstrations.root={good},{short}"], "experts must be between 1 and 10 (the trajectories recorded in {short}/hopper/demonstrations.npz), got 20"),
    (["-m", "reward=env,sqrt", "env=hopper,walker2d", "demonstrations.root={good}"], "no expert data at {good}/walker2d/metadata.json"),
    (["device=cuda"], "device=cuda, but no CUDA GPU is visible"),
    (["precision=fp16"], "precision must be one of fp32, bf16, got 'fp16'"),
    (["hydra.run.dir={a_file}/run"], "cannot create the output folder"),
    (["hydra.run.dir=/proc/ail/run"], "cannot create the output folder /proc/ail/run: /proc is not"),  # root too
    (["reward.shape._target_=ail.rewards.nosuch"], "reward.shape._target_='ail.rewards.nosuch' does not resolve"),
    (["env.id=Nope-v0"], "unknown gymnasium environment 'Nope-v0'"),
    (["reward=sqrt", "demonstrations.root={good}", "total_steps=256", "rl.rollout_steps=256",
      "rl.minibatches=2", "eval.episodes=1", "discriminator.warmup_updates=0",
      "hydra.run.dir={interrupted}"],
     "was made with another config (differs in reward.formula, reward.name"),
]  # fmt: skip


OTHER_CASES = [
    ("ail.experts", [], "the first argument is one of train, record, anchors, evaluate"),
    ("ail.experts", ["fly", "env=hopper"], "the first argument is one of train, record"),
    ("ail.experts", ["train", "env=nosuch"], "Could not find 'env/nosuch' (valid: ant,"),
    ("ail.experts", ["record", "env=hopper", "demonstrations.root={empty}"], "no trained expert in"),
    ("ail.experts", ["evaluate", "env=hopper", "episodes=x"], "episodes must be a positive integer"),
    ("ail.experts", ["record", "env=ant", "demonstrations.root={shipped}"], "ships the expert of training step 640000, which is not among the candidates (steps 780032): recording now would ship another policy; add replace=true"),
    ("ail.experts", ["record", "env=ant", "replace=yes"], "replace must be true or false, got 'yes'"),
    ("ail.experts", ["train", "env=hopper", "total_steps=0", "demonstrations.root={empty}"], "total_steps must be a positive integer"),
    ("ail.experts", ["evaluate", "env=ant_without_contact_forces"], "experts train and record on Ant-v5 as gymnasium makes it"),
    ("ail.sweep", ["env=nosuch"], "Could not find 'env/nosuch'"),
    ("ail.sweep", ["seed=[0"], "no viable alternative"),
    ("ail.report", ["{empty}", "--out", "{empty}/report"], "no runs found under"),
    ("ail.report", ["{empty}/nosuch", "--out", "{empty}/report"], "no such folder:"),
    ("ail.evaluate", ["{empty}"], "is neither a run folder (config.yaml) nor an expert's"),
    ("ail.evaluate", ["{empty}/nowhere"], "is not a folder"),
    ("ail.evaluate", ["{interrupted}", "episodes=0"], "episodes must be a positive integer"),
    ("ail.evaluate", ["{interrupted}", "policy=worst"], "policy must be best or last"),
    ("ail.evaluate", ["{interrupted}", "colour=red"], "unknown option 'colour=red'"),
    ("ail.evaluate", [str(EXPERTS_DIR / "hopper"), "policy=last"], "is an expert's folder, whose one policy is actor.pt: policy=last is for run folders"),
    ("ail.status", ["reward=nosuch"], "Could not find 'reward/nosuch'"),
]  # fmt: skip
EXPERT_COUNTS = [["experts=0"], ["experts=21"], ["-m", "experts=5,21"]]


def tree(root: Path) -> dict[str, bytes | None]:
    """Every path below `root` with its file's bytes (None for a folder)."""
    return {
        str(path.relative_to(root)): path.read_bytes() if path.is_file() else None
        for path in sorted(root.rglob("*"))
    }


@pytest.fixture(scope="module")
def roots_before(roots):
    """The roots as they are before any command of this file ran."""
    return tree(roots)


@pytest.fixture(scope="module")
def outcomes(roots, roots_before, tmp_path_factory):
    """Every command line of this file run in one child process (tests/commands.py): what each
    would have exited with and printed, and its working folder, by (test, module, arguments)."""
    commands = [("case", "ail.train", args, roots) for args, _ in CASES]  # from a temporary
    commands += [("other", m, args, roots) for m, args, _ in OTHER_CASES]  # folder: a failed
    commands += [  # run's folder must not land in runs/; an empty folder each for the counts
        ("count", "ail.train", [*args, "demonstrations.root={good}"], tmp_path_factory.mktemp("n"))
        for args in EXPERT_COUNTS
    ]
    commands.append(("help", "ail.sweep", ["--help"], roots))
    folders = {p.name: p for p in roots.iterdir()}
    results = run_commands(
        [(m, [a.format(**folders) for a in args], cwd) for _, m, args, cwd in commands]
    )
    return {
        (test, m, tuple(args)): (result, cwd)
        for (test, m, args, cwd), result in zip(commands, results, strict=True)
    }


@pytest.mark.parametrize("args, fragment", CASES, ids=[" ".join(a)[:40] for a, _ in CASES])
def test_bad_input_fails_with_one_line(roots, outcomes, args, fragment):
    if "device=cuda" in args and torch.cuda.is_available():
        pytest.skip("a GPU is present")
    folders = {p.name: p for p in roots.iterdir()}
    result, _ = outcomes["case", "ail.train", tuple(args)]
    assert result.returncode == 1, result.stderr[-1500:]
    errors = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1, result.stderr[-1500:]
    assert fragment.format(**folders) in errors[0]
    assert "Traceback" not in result.stderr


def test_an_unknown_reward_lists_every_shape(outcomes):
    result, _ = outcomes["case", "ail.train", ("reward=nosuch",)]
    assert result.returncode == 1
    assert [name for name in SHAPES if name not in result.stderr] == []


@pytest.mark.parametrize("args", EXPERT_COUNTS)
def test_an_expert_count_out_of_range_stops_before_any_folder(roots, outcomes, args):
    result, cwd = outcomes["count", "ail.train", (*args, "demonstrations.root={good}")]
    assert result.returncode == 1
    assert result.stderr.splitlines() == [
        "error: experts must be between 1 and 20 (the trajectories recorded in "
        f"{roots / 'good' / 'hopper' / 'demonstrations.npz'}), got {args[-1][-2:].lstrip('=')}"
    ]
    assert result.stdout == "" and list(cwd.iterdir()) == []  # nothing printed or made


def test_missing_simulator_says_what_to_install(monkeypatch):
    def make(env_id, **kwargs):
        raise gym.error.DependencyNotInstalled("Box2D is not installed, run `pip install box2d`")

    monkeypatch.setattr(gym, "make", make)
    with pytest.raises(
        ValueError,
        match=r"BipedalWalker-v3 needs a simulator .*: pip install 'gymnasium\[box2d\]' \(",
    ):
        check_env(EnvConfig(name="bipedalwalker", id="BipedalWalker-v3", max_episode_steps=1600))


@pytest.mark.parametrize(
    "module, args, fragment",
    OTHER_CASES,
    ids=[f"{m} {' '.join(a)}"[:40] for m, a, _ in OTHER_CASES],
)
def test_other_entry_points_fail_with_one_line(outcomes, module, args, fragment):
    result, _ = outcomes["other", module, tuple(args)]
    assert result.returncode == 1, result.stderr[-1500:]
    errors = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and fragment in errors[0], result.stderr[-1500:]
    assert "Traceback" not in result.stderr and result.stdout == ""


def test_failed_commands_change_nothing(outcomes, roots, roots_before):
    """Every failed command (and `ail.sweep --help`), run from the roots folder, leaves it as
    it was: no file changed (the interrupted run's included), none made (no run folder for bad
    demonstrations, no log in the interrupted run), `--out {empty}/report` nothing."""
    assert outcomes and list((roots / "empty").iterdir()) == []
    after = tree(roots)
    assert [path for path, data in roots_before.items() if after.get(path) != data] == []
    assert [path for path in after if path not in roots_before] == []


def test_sweep_help_prints_the_usage(outcomes):
    result, _ = outcomes["help", "ail.sweep", ("--help",)]
    assert result.returncode == 0 and "python -m ail.sweep +experiment=table1" in result.stdout


@pytest.mark.parametrize("setting", ["processes=0", "size=0"])
def test_the_launcher_checks_its_settings_when_preflight_is_skipped(tmp_path, monkeypatch, setting):
    """HYDRA_FULL_ERROR=1 skips preflight; the launcher's own check names the setting (not a
    ZeroDivisionError or a population of one) before any job folder is made (Hydra has
    written the sweep's multirun.yaml)."""
    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")
    sweep = tmp_path / "sweep"
    (result,) = run_commands(
        [("ail.train", ["-m", "seed=0,1", f"hydra.launcher.{setting}", f"hydra.sweep.dir={sweep}"],
          tmp_path)]
    )  # fmt: skip
    assert result.returncode == 1
    name, value = setting.split("=")
    assert f"ConfigError: hydra.launcher.{name} must be a positive integer, got {value}" in (
        result.stderr
    ), result.stderr[-1500:]
    assert [path.name for path in sweep.iterdir()] == ["multirun.yaml"]
