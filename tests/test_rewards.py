import math

import numpy as np
import pytest
import torch
import yaml
from hydra.utils import instantiate
from hypothesis import given
from hypothesis import strategies as st
from tensordict import TensorDict

from ail import CONF_DIR, PROJECT_ROOT
from ail.rewards import PAPER_IDS, SHAPES, DiscriminatorReward, EnvironmentReward, ReturnScaler
from tests.conftest import make_cfg

X = torch.linspace(-12, 12, 241, dtype=torch.float64)
D = torch.sigmoid(X)
FORMULAS = {
    "logit": torch.log(D) - torch.log(1 - D),
    "prob": D,
    "positive_log": -torch.log(1 - D),
    "negative_log": torch.log(D),
    "exp": torch.exp(D),
    "inverse": -1 / D,
    "square": D**2,
    "sqrt": torch.sqrt(D),
}
# Ranges of the paper (IV.C), checked on the grid above.
RANGES = {
    "prob": (0, 1),
    "square": (0, 1),
    "sqrt": (0, 1),
    "positive_log": (0, math.inf),
    "negative_log": (-math.inf, 0),
    "exp": (1, math.e),
    "inverse": (-math.inf, -1),
    "logit": (-math.inf, math.inf),
}
FINITE_FLOAT32 = st.floats(allow_nan=False, allow_infinity=False, width=32)


@pytest.mark.parametrize("name", SHAPES)
def test_shape_matches_its_formula(name):
    torch.testing.assert_close(SHAPES[name](X), FORMULAS[name], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("name", SHAPES)
def test_shape_range_and_monotonicity(name):
    values = SHAPES[name](X)
    low, high = RANGES[name]
    assert (values > low).all() and (values < high).all()
    assert (values.diff() > 0).all(), "every shape increases with the logit"


@pytest.mark.parametrize("name", SHAPES)
def test_shape_is_finite_at_extreme_float64_logits(name):  # float32: the properties below
    x = torch.tensor([-800.0, -100.0, -30.0, 0.0, 30.0, 100.0, 800.0], dtype=torch.float64)
    assert torch.isfinite(SHAPES[name](x)).all()


@given(st.lists(FINITE_FLOAT32, min_size=1, max_size=64))
def test_every_shape_is_finite_for_any_finite_logit(values):
    x = torch.tensor(values, dtype=torch.float32)
    for name, shape in SHAPES.items():
        assert torch.isfinite(shape(x)).all(), name


@given(FINITE_FLOAT32, FINITE_FLOAT32)
def test_every_shape_is_non_decreasing(a, b):
    low, high = torch.tensor(sorted([a, b]), dtype=torch.float32)
    for name, shape in SHAPES.items():
        assert shape(low) <= shape(high), name


def test_inverse_clamp_is_the_documented_one():
    """-1/D clamped at the logit -30, that is at -(1 + e^30), and not a hair above it."""
    inverse = SHAPES["inverse"]
    at_clamp = inverse(torch.tensor(-30.0, dtype=torch.float64))
    assert at_clamp.item() == pytest.approx(-1 - math.exp(30), rel=1e-12)
    assert inverse(torch.tensor(-100.0, dtype=torch.float64)) == at_clamp
    assert inverse(torch.tensor(-29.99, dtype=torch.float64)) > at_clamp


def test_paper_ids_follow_the_paper_order():
    assert PAPER_IDS == {
        "logit": "R1", "prob": "R2", "positive_log": "R3", "negative_log": "R4",
        "exp": "R5", "inverse": "R6", "square": "R7", "sqrt": "R8",
    }  # fmt: skip


@pytest.mark.parametrize("name", SHAPES)
def test_each_reward_yaml_targets_its_shape(name):
    spec = yaml.safe_load((CONF_DIR / "reward" / f"{name}.yaml").read_text())
    assert spec["name"] == name and spec["paper_id"] == PAPER_IDS[name]
    assert instantiate(spec["shape"]).func is SHAPES[name]


def test_a_user_shape_is_a_yaml_file_naming_a_function(tmp_path, expert_root):
    """The README's conf/reward/tanh.yaml, as written there, is a shape a run trains with."""
    from ail.factory import build

    readme = (PROJECT_ROOT / "README.md").read_text()
    (tmp_path / "reward").mkdir()
    example = readme.split("# conf/reward/tanh.yaml\n", 1)[1].split("```", 1)[0]
    (tmp_path / "reward" / "tanh.yaml").write_text(example)
    cfg = make_cfg(
        ["reward=tanh", f"hydra.searchpath=[file://{tmp_path}]",
         f"demonstrations.root={expert_root}"],
        output_dir=tmp_path / "run",
    )  # fmt: skip
    parts = build([cfg], torch.device("cpu"))
    expert = parts.experts[0]
    batch = TensorDict(  # [members, samples]: a population of one
        observation=expert.observations[None],
        action=expert.actions[None],
        batch_size=[1, len(expert)],
    )
    logits = parts.discriminator(batch["observation"], batch["action"])
    assert torch.equal(parts.reward_fn.shaped(batch), torch.tanh(logits))
    assert parts.reward_fn.scaler is not None  # the example's normalize: true


@pytest.mark.parametrize(
    "overrides, scaled",
    [([], True), (["reward.normalize=false"], False), (["reward=env"], False)],
    ids=["shape", "shape-unscaled", "env"],
)
def test_reward_normalize_decides_whether_the_return_is_scaled(
    tmp_path, expert_root, overrides, scaled
):
    """The learner's reward is divided by its return's running std only where `normalize`
    says so: every shape's YAML says true, the environment's reward (conf/reward/env.yaml) false."""
    from ail.factory import build

    cfg = make_cfg([f"demonstrations.root={expert_root}", *overrides], output_dir=tmp_path / "run")
    parts = build([cfg], torch.device("cpu"))
    assert (parts.reward_fn.scaler is not None) is scaled


def test_return_scaler_divides_by_return_std_and_keeps_sign():
    scaler = ReturnScaler(gamma=0.9)
    rewards = torch.tensor([[1.0], [-2.0], [3.0], [-1.0]])
    done = torch.tensor([[False], [True], [False], [False]])
    scaler.update(rewards, done)
    returns = torch.tensor([1.0, 0.9 * 1 - 2.0, 3.0, 0.9 * 3 - 1.0], dtype=torch.float64)
    assert scaler.std == pytest.approx(math.sqrt(returns.var(unbiased=False).item() + 1e-8))
    scaled = scaler(rewards)
    assert torch.equal(torch.sign(scaled), torch.sign(rewards))
    torch.testing.assert_close(scaled, rewards / scaler.std)


def test_return_scaler_carries_the_running_return_across_batches():
    whole, split = ReturnScaler(0.99), ReturnScaler(0.99)
    rewards = torch.rand(50, 1)
    done = torch.zeros(50, 1, dtype=torch.bool)
    done[20] = True
    whole.update(rewards, done)
    split.update(rewards[:30], done[:30])
    split.update(rewards[30:], done[30:])
    assert whole.std == pytest.approx(split.std)


def test_discriminator_reward_uses_the_current_discriminator():
    class Constant(torch.nn.Module):
        value = 0.0

        def forward(self, obs, action):
            return torch.full((obs.shape[0], 1), self.value)

    disc = Constant()
    reward = DiscriminatorReward([SHAPES["prob"]], disc, scaler=None)
    td = {"observation": torch.zeros(4, 2), "action": torch.zeros(4, 1)}
    assert torch.allclose(reward(td), torch.full((4, 1), 0.5))
    disc.value = 100.0
    assert torch.allclose(reward(td), torch.ones(4, 1))


def test_each_member_reads_its_own_shape():
    class Zero(torch.nn.Module):
        def forward(self, obs, action):
            return torch.zeros(*obs.shape[:-1], 1)

    reward = DiscriminatorReward([SHAPES["prob"], SHAPES["positive_log"]], Zero(), scaler=None)
    td = {"observation": torch.zeros(2, 3, 2), "action": torch.zeros(2, 3, 1)}
    rewards = reward(td)
    assert torch.allclose(rewards[0], torch.full((3, 1), 0.5))  # D = sigmoid(0)
    assert torch.allclose(rewards[1], torch.full((3, 1), math.log(2)))  # -log(1 - D)


def test_the_environment_reward_is_divided_by_its_return_std_only_when_asked():
    """The reference row's PPO trains on the true reward scaled as Kostrikov's VecNormalize
    scales it: by the running std of the discounted return (reset where episodes end)."""
    from tensordict import TensorDict

    rewards = torch.tensor([[3.0, 2.0, 4.0, 1.0]])
    done = torch.tensor([[False, True, False, False]])
    batch = TensorDict({"next": {"reward": rewards, "done": done}}, [1, 4])
    assert EnvironmentReward().observe(batch) == [{}]
    assert torch.equal(EnvironmentReward()(batch), rewards)
    scaled = EnvironmentReward(ReturnScaler(gamma=0.5))
    (metrics,) = scaled.observe(batch)
    returns = np.array([3.0, 3.5, 4.0, 3.0])  # 2 + 0.5 * 3, then a new episode
    std = math.sqrt(returns.var() + 1e-8)
    assert metrics["reward/return_std"] == pytest.approx(std, rel=1e-5)
    assert torch.allclose(scaled(batch), rewards / std)
