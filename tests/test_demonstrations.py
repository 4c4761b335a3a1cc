import json

import numpy as np
import pytest

from ail import demonstrations
from ail.demonstrations import DemonstrationError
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


def test_subsampling_keeps_every_kth_transition(tmp_path):
    arrays, _ = fake_demonstrations(tmp_path, length=40)
    demos = load(tmp_path, 2, subsample=4)
    assert len(demos) == 2 * 10
    assert np.array_equal(demos.actions.numpy()[:10], arrays["actions"][0:40:4])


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
    assert on_disk["sha256"] == metadata["sha256"]
    assert len(on_disk["sha256"]) == 64
