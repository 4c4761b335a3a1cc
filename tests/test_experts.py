import csv
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from ail import EXPERTS_DIR, PROJECT_ROOT, demonstrations, experts, provenance
from ail.checkpoints import Member, restore, resume_checkpoint
from ail.envs import make_env, random_policy
from ail.factory import build
from ail.files import sha256_of
from ail.train import train
from tests.conftest import make_cfg


def experts_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "ail.experts", *args],
        cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip


def test_train_record_load_evaluate(tmp_path):
    root = f"demonstrations.root={tmp_path}"
    trained = experts_cli(
        "train", "env=hopper", root, "total_steps=768", "rl.start_steps=512",
        "eval.interval=256", "eval.episodes=1", "rl.buffer_size=2000",
    )  # fmt: skip
    assert trained.returncode == 0, trained.stderr[-2000:]
    assert (tmp_path / "hopper" / "training" / "best.pt").exists()
    assert (tmp_path / "hopper" / experts.STATE_DIR / "best.pt").exists()

    recorded = experts_cli("record", "env=hopper", root)
    assert recorded.returncode == 0, recorded.stderr[-2000:]
    meta = json.loads((tmp_path / "hopper" / "metadata.json").read_text())
    assert meta["env_id"] == "Hopper-v5" and meta["episodes"] == 20
    assert meta["random_episodes"] >= 20 and meta["training_steps"] > 0
    assert meta["zero_action_episodes"] == 20 and "zero_action_normalized_return" in meta
    assert meta["versions"] == provenance.library_versions()  # what a run's summary records
    arrays = demonstrations.load_arrays(tmp_path / "hopper")
    assert arrays["episode_lengths"].sum() == len(arrays["observations"])
    assert arrays["observations"].dtype == np.float32
    # Every episode ends terminated or truncated, and only there.
    ends = np.cumsum(arrays["episode_lengths"]) - 1
    done = arrays["terminated"] | arrays["truncated"]
    assert np.array_equal(np.flatnonzero(done), ends)
    # each episode's return is its recorded rewards' sum
    starts = ends + 1 - arrays["episode_lengths"]
    sums = np.add.reduceat(arrays["rewards"].astype(np.float64), starts)
    assert meta["episode_returns"] == pytest.approx(sums.tolist(), rel=1e-5)
    assert meta["expert_return_mean"] == pytest.approx(np.mean(meta["episode_returns"]))
    # the expert is the kept policy (one per evaluation) that did best in the selection episodes
    assert sorted(p.name for p in (tmp_path / "hopper" / "training" / "policies").iterdir()) == [
        "000000256.pt", "000000512.pt", "000000768.pt"
    ]  # fmt: skip
    candidates = meta["selection"]["candidates"]
    assert sorted(c["step"] for c in candidates) == [256, 512, 768]
    chosen = max(candidates, key=lambda c: c["selection_return"])
    assert meta["training_steps"] == chosen["step"]
    assert meta["checkpoint_eval_return"] == chosen["eval_return"]
    policy = torch.load(
        tmp_path / "hopper" / "training" / "policies" / f"{chosen['step']:09d}.pt",
        weights_only=False,
    )["policy"]["actor"]
    shipped = torch.load(tmp_path / "hopper" / experts.ACTOR_FILE, weights_only=False)["actor"]
    assert all(torch.equal(shipped[k], policy[k]) for k in policy)
    # a fresh clone has the committed state only: the expert recorded is still a candidate
    shutil.rmtree(tmp_path / "hopper" / "training")
    cfg = experts.expert_config(["env=hopper", root])
    assert chosen["step"] in [c["counters"]["steps"] for c in experts.candidate_policies(cfg)]
    experts.check_shipped_is_a_candidate(tmp_path / "hopper", experts.candidate_policies(cfg))

    demos = demonstrations.load("hopper", "Hopper-v5", 11, 3, 5, root=tmp_path)
    assert len(demos) == arrays["episode_lengths"][:5].sum()

    evaluated = experts_cli("evaluate", "env=hopper", "episodes=5", root)
    assert evaluated.returncode == 0, evaluated.stderr[-2000:]
    last = evaluated.stdout.strip().splitlines()[-1]
    assert last.startswith("mean_return=")
    first_five = np.mean(meta["episode_returns"][:5])
    # the same episodes through the same loop: equal up to the printed rounding
    assert float(last.split("=")[1]) == pytest.approx(first_five, abs=0.006)


SHIPPED = sorted(p.parent.name for p in EXPERTS_DIR.glob("*/metadata.json"))


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_metadata_parses_and_matches_its_file(name):
    meta = json.loads((EXPERTS_DIR / name / "metadata.json").read_text())
    assert sha256_of(EXPERTS_DIR / name / meta["data_file"]) == meta["sha256"]
    assert meta["expert_return_mean"] > meta["random_return_mean"]
    assert (EXPERTS_DIR / name / "actor.pt").exists()


def test_every_task_ships_an_expert():
    """One per task, which env options name (ant_without_contact_forces observes ant's)."""
    options = [p.stem for p in (PROJECT_ROOT / "conf" / "env").glob("*.yaml")]
    assert SHIPPED == sorted({make_cfg([f"env={option}"]).env.name for option in options})


@pytest.mark.parametrize("name", ["hopper", "walker2d"])
def test_shipped_expert_reproduces_its_recorded_return(name):
    meta = json.loads((EXPERTS_DIR / name / "metadata.json").read_text())
    evaluated = experts_cli("evaluate", f"env={name}", "episodes=5")
    assert evaluated.returncode == 0, evaluated.stderr[-2000:]
    mean_return = float(evaluated.stdout.strip().splitlines()[-1].split("=")[1])
    # The recording's first 5 episode seeds, replayed. Not to the digit: another MuJoCo version
    # or CPU changes the contacts' rounding, and trajectories drift apart (here, MuJoCo 4.1.0
    # against the recording's 4.0.1: 3008 vs 2995 on hopper, 4012 vs 3905 on walker2d).
    assert mean_return == pytest.approx(np.mean(meta["episode_returns"][:5]), rel=0.05)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_expert_meets_its_target_and_the_zero_action_bound(name):
    meta = json.loads((EXPERTS_DIR / name / "metadata.json").read_text())
    zero = meta["zero_action_normalized_return"]
    expected = (meta["zero_action_return_mean"] - meta["random_return_mean"]) / (
        meta["expert_return_mean"] - meta["random_return_mean"]
    )
    assert zero == pytest.approx(expected)
    assert meta["zero_action_episodes"] == 20
    if name not in experts.ZERO_ACTION_EXEMPT:
        assert zero <= experts.ZERO_ACTION_BOUND
    assert meta["expert_return_mean"] >= experts.TARGETS[name]


def test_reacher_zero_action_score_is_recorded_as_the_exception():
    meta = json.loads((EXPERTS_DIR / "reacher" / "metadata.json").read_text())
    assert meta["zero_action_normalized_return"] > experts.ZERO_ACTION_BOUND


def test_candidates_are_the_trainings_own_policies(tmp_path):
    cfg = experts.expert_config(["env=hopper", f"demonstrations.root={tmp_path}"])
    training = OmegaConf.to_container(
        experts.expert_config(["env=hopper", "rl.start_steps=512"]), resolve=True
    )  # the training's config need not be the one `record` is called with

    def snapshot(path, steps, eval_return, **changes):
        path.parent.mkdir(parents=True, exist_ok=True)
        config = {**training, **changes}
        state = {"config": config, "counters": {"steps": steps}, "eval_return": eval_return}
        torch.save({**state, "policy": {}}, path)

    folder = tmp_path / "hopper" / "training"
    snapshot(folder / "best.pt", 1000, 10.0)
    snapshot(folder / "policies" / "000000500.pt", 500, 5.0)
    snapshot(folder / "policies" / "000000800.pt", 800, 8.0, total_steps=2000)  # lengthened
    snapshot(folder / "policies" / "000000900.pt", 900, 99.0, seed=1)  # another training's
    ranked = [c["counters"]["steps"] for c in experts.candidate_policies(cfg)]
    assert ranked == [1000, 800, 500]


def test_anchors_do_not_depend_on_what_ran_before(monkeypatch):
    """BipedalWalker's Box2D world keeps state across an env's resets, so each rollout runs in
    an env of its own: the anchors measured after other episodes ran in this process are
    those measured before, and a reset env's episode is not a fresh env's."""
    monkeypatch.setattr(experts, "RANDOM_EPISODES", 2)
    monkeypatch.setattr(experts, "ZERO_EPISODES", 2)
    cfg = experts.expert_config(["env=bipedalwalker"])
    space = make_env(cfg.env).action_space
    before = experts.measure_anchors(cfg, space, 250.0)
    experts.rollout_episodes(cfg, random_policy(space), 2, seed=7)
    assert experts.measure_anchors(cfg, space, 250.0) == before

    def episode(env, seed):  # the observations of a fixed random walk from reset(seed)
        observations = [env.reset(seed=seed)[0]]
        for action in np.random.default_rng(3).uniform(-1, 1, (400, 4)).astype(np.float32):
            observation, _, terminated, truncated, _ = env.step(action)
            observations.append(observation)
            if terminated or truncated:
                break
        return np.array(observations)

    used = make_env(cfg.env)
    # After 1 episode (seed 1, 2, 3, 7 or 8) or 3-6 (seed 7) this walk from reset(seed=1) equals a
    # fresh env's; after 2 (7 and 8, 7 twice, 1 twice) it ends 3 steps sooner: history counts.
    for seed in (7, 8):
        episode(used, seed)
    fresh, after = episode(make_env(cfg.env), seed=1), episode(used, seed=1)
    assert np.array_equal(fresh, episode(make_env(cfg.env), seed=1))
    assert fresh.shape != after.shape or not np.array_equal(fresh, after)


def test_training_continues_from_the_committed_state_without_the_buffer(tmp_path):
    args = [
        "env=hopper", f"demonstrations.root={tmp_path}", "total_steps=4096",
        "rl.start_steps=256", "rl.buffer_size=5000", "rl.batch_size=32",
        "eval.interval=512", "eval.episodes=1", "checkpoint.interval=1024",
    ]  # fmt: skip
    state_dir = tmp_path / "hopper" / experts.STATE_DIR
    proc = subprocess.Popen(
        [sys.executable, "-m", "ail.experts", "train", *args],
        cwd=PROJECT_ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    deadline = time.time() + 300
    while not (state_dir / "checkpoint.pt").exists():
        assert proc.poll() is None and time.time() < deadline
        time.sleep(0.05)
    proc.kill()
    proc.wait()
    shutil.rmtree(tmp_path / "hopper" / "training")  # a fresh clone has only the state
    saved = torch.load(state_dir / "checkpoint.pt", weights_only=False)
    assert saved["learner"]["buffer"] is None
    assert (state_dir / "checkpoint.pt").stat().st_size < 5e6

    cfg = experts.expert_config(args)
    out_dir = Path(cfg.output_dir)
    parts = build([cfg], torch.device("cpu"))
    checkpoint = resume_checkpoint(cfg, out_dir)
    state = torch.load(checkpoint, weights_only=False)
    counters = restore([state], [checkpoint], [Member(cfg, [], out_dir)], parts)
    assert counters.steps == saved["counters"]["steps"] >= 1024
    resumed = parts.learner.state_dict(with_data=False)
    for key in ("actor", "critic", "target_actor", "target_critic"):
        for name, tensor in saved["learner"][key].items():
            assert torch.equal(resumed[key][name], tensor), (key, name)
    for key in ("actor_optimizer", "critic_optimizer"):
        for index, moments in saved["learner"][key]["state"].items():
            assert torch.equal(resumed[key]["state"][index]["exp_avg"], moments["exp_avg"])
    assert resumed["counters"] == saved["learner"]["counters"]
    assert len(parts.learner.buffer) == 0

    summary = train(cfg)
    assert summary["steps"] >= 4096 and summary["resumed_from_step"] == counters.steps
    with open(out_dir / "metrics.csv") as f:
        steps = [int(row["step"]) for row in csv.DictReader(f)]
    assert steps == sorted(set(steps)) and steps[0] == 512 and steps[-1] >= 4096
