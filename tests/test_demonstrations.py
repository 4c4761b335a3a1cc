import hashlib
import json

import numpy as np
import pytest
import torch

from ail import demonstrations
from ail.demonstrations import DemonstrationError, member_batches
from ail.members import generators
from tests.conftest import HOPPER_ACT, HOPPER_OBS, fake_demonstrations


def load(root, n=5, **kw):
    args = dict(env_name="hopper", env_id="Hopper-v5", obs_dim=HOPPER_OBS, action_dim=HOPPER_ACT)
    args.update(kw)
    return demonstrations.load(num_trajectories=n, root=root, **args)


def test_round_trip_is_bit_identical(tmp_path):
    arrays, metadata = fake_demonstrations(tmp_path)
    loaded = demonstrations.load_arrays(tmp_path / "hopper")
    for name, array in arrays.items():
        assert loaded[name].dtype == array.dtype
        assert np.array_equal(loaded[name], array)
    # Plain numpy reads it: the format needs none of the project's classes.
    with np.load(tmp_path / "hopper" / "demonstrations.npz") as raw:
        assert set(raw.files) == set(demonstrations.ARRAYS)


@pytest.mark.parametrize("n", [1, 5, 10, 20])
def test_first_n_trajectories(tmp_path, n):
    arrays, _ = fake_demonstrations(tmp_path, length=40)
    demos = load(tmp_path, n)
    assert len(demos) == 40 * n
    assert np.array_equal(demos.observations.numpy(), arrays["observations"][: 40 * n])


@pytest.mark.parametrize("absorbing", [False, True])
def test_features_keep_the_recorded_columns_an_env_observes(tmp_path, absorbing):
    arrays, _ = fake_demonstrations(tmp_path, length=40)
    columns = [0, 1, 2, 5, 6, 7]  # e.g. an env option that leaves out parts of the observation
    demos = load(tmp_path, 2, features=columns, absorbing=absorbing)
    recorded = arrays["observations"][:80][:, columns]
    observed = demos.observations.numpy()
    assert observed.shape[1] == len(columns) + absorbing
    assert np.array_equal(observed[:80, : len(columns)], recorded)


def test_subsampling_keeps_every_kth_transition_from_an_offset_below_k(tmp_path):
    arrays, _ = fake_demonstrations(tmp_path, length=40)
    # each fake action row is unique: find where every kept row came from
    where = {tuple(row): i for i, row in enumerate(arrays["actions"])}
    offsets = set()
    for seed in range(6):
        demos = load(tmp_path, 3, subsample=4, selection="random", seed=seed)
        kept = np.array([where[tuple(row)] for row in demos.actions.numpy()])
        position = 0
        for trajectory in demos.trajectories:
            rows = kept[position : position + 10]
            position += 10
            offset = rows[0] - 40 * trajectory
            assert 0 <= offset < 4
            assert np.array_equal(rows, 40 * trajectory + np.arange(offset, 40, 4))
            offsets.add(int(offset))
        assert position == len(kept)
    assert len(offsets) > 1, offsets  # drawn, not always the first transition


def test_random_selection_is_fixed_by_the_seed_and_differs_between_seeds(tmp_path):
    fake_demonstrations(tmp_path)
    draws = {s: load(tmp_path, 5, subsample=20, selection="random", seed=s) for s in range(5)}
    again = load(tmp_path, 5, subsample=20, selection="random", seed=3)
    assert again.trajectories == draws[3].trajectories
    assert np.array_equal(again.observations.numpy(), draws[3].observations.numpy())
    assert len({tuple(d.trajectories) for d in draws.values()}) == 5
    assert all(len(set(d.trajectories)) == 5 for d in draws.values())


def test_first_selection_ignores_the_seed(tmp_path):
    fake_demonstrations(tmp_path)
    assert load(tmp_path, 5, selection="first", seed=4).trajectories == [0, 1, 2, 3, 4]


def test_batches_pass_over_each_members_data_without_replacement(tmp_path):
    fake_demonstrations(tmp_path, episodes=3, length=40)
    two, three = load(tmp_path, 2), load(tmp_path, 3)  # 80 and 120 samples, 2 and 3 batches
    batches = [obs for obs, _ in member_batches([two, three], 32, 6, generators([0, 1]))]
    assert len(batches) == 6 and all(b.shape == (2, 32, HOPPER_OBS) for b in batches)
    for member, data, per_pass in ((0, two, 2), (1, three, 3)):
        own = {tuple(r) for r in data.observations.tolist()}
        for start in range(0, 6, per_pass):
            drawn = torch.cat([b[member] for b in batches[start : start + per_pass]]).tolist()
            assert len({tuple(r) for r in drawn}) == 32 * per_pass  # no row twice in a pass
            assert {tuple(r) for r in drawn} <= own  # and every row its own data's


def test_data_shorter_than_a_batch_fails_in_one_line_instead_of_looping(tmp_path):
    fake_demonstrations(tmp_path, episodes=2, length=40)
    demos = load(tmp_path, 2)  # 80 samples
    with pytest.raises(DemonstrationError, match=r"80 demonstration samples make no batch of 128"):
        next(member_batches([demos], 128, 1, generators([0])))
    assert list(member_batches([demos], 128, 0, generators([0]))) == []  # none asked for


def test_missing_files_say_how_to_record(tmp_path):
    with pytest.raises(DemonstrationError, match="python -m ail.experts record env=hopper"):
        load(tmp_path)


def test_too_many_trajectories(tmp_path):
    fake_demonstrations(tmp_path, episodes=3)
    with pytest.raises(DemonstrationError, match="experts=5, but .* holds 3"):
        load(tmp_path, 5)


def test_checksum_mismatch_names_the_file(tmp_path):
    fake_demonstrations(tmp_path)
    data = tmp_path / "hopper" / "demonstrations.npz"
    raw = bytearray(data.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    data.write_bytes(bytes(raw))
    with pytest.raises(DemonstrationError, match="demonstrations.npz is corrupt"):
        load(tmp_path)


def test_other_task_is_rejected(tmp_path):
    fake_demonstrations(tmp_path)
    with pytest.raises(
        DemonstrationError, match="'Hopper-v5', but the run's task is 'Walker2d-v5'"
    ):
        load(tmp_path, env_id="Walker2d-v5")
    with pytest.raises(DemonstrationError, match="obs_dim is 11, but Hopper-v5 has 17"):
        load(tmp_path, obs_dim=17)


def test_metadata_records_the_checksum(tmp_path):
    _, metadata = fake_demonstrations(tmp_path)
    on_disk = json.loads((tmp_path / "hopper" / "metadata.json").read_text())
    data = (tmp_path / "hopper" / on_disk["data_file"]).read_bytes()
    assert on_disk["sha256"] == metadata["sha256"] == hashlib.sha256(data).hexdigest()


def test_a_draw_reports_the_recorded_returns_of_the_episodes_it_holds(tmp_path):
    arrays, _ = fake_demonstrations(tmp_path, length=40)
    demos = load(tmp_path, 5, selection="random", seed=1)
    per_episode = arrays["rewards"].astype(np.float64).reshape(20, 40).sum(axis=1)
    assert demos.returns == pytest.approx(per_episode[demos.trajectories].tolist())
    text = demos.describe()
    assert str(demos.trajectories) in text
    assert f"mean {per_episode[demos.trajectories].mean():.1f}" in text


def test_the_shipped_ant_draw_of_seed_1_holds_two_failed_expert_episodes():
    # Why the log line exists: the anchor (the mean of all 20) hides what one seed imitates.
    metadata = demonstrations.read_metadata(demonstrations.folder_for("ant"))
    demos = demonstrations.load(
        "ant", "Ant-v5", metadata["obs_dim"], metadata["action_dim"], 5, 20,
        selection="random", seed=1,
    )  # fmt: skip
    assert sorted(round(r) for r in demos.returns)[:2] == [-64, 1726]
    assert "the anchor, over all recorded: 3648.4" in demos.describe()
