"""The factory of a population's parts (`ail.checkpoints.Parts`) from its members' configs:
envs, observation normalizer, learner, and, where the reward is a discriminator's, the expert
data, the discriminator and the shaped reward."""

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from ail import demonstrations
from ail import members as members_
from ail.absorbing import absorbing_sample
from ail.checkpoints import Parts
from ail.config import ConfigError
from ail.discriminator import Discriminator
from ail.envs import Collector, make_resumable_env, recorded_features
from ail.learners import make_learner
from ail.normalization import ObservationNormalizer
from ail.rewards import DiscriminatorReward, EnvironmentReward, ReturnScaler
from ail.schedule import discriminator_schedules


def build(cfgs: list[DictConfig], device: torch.device) -> Parts:
    """The population's parts; `cfgs` differ only in what members may differ in
    (`ail.train.member_key`)."""
    cfg, members = cfgs[0], len(cfgs)
    gens = members_.generators([c.seed for c in cfgs])
    envs = [make_resumable_env(cfg.env, cfg.absorbing) for _ in cfgs]
    eval_envs = [make_resumable_env(cfg.env, cfg.absorbing) for _ in cfgs]
    # obs_dim: the networks' inputs (with absorbing states, the task's features + indicator)
    obs_dim, action_dim = envs[0].observation_space.shape[0], envs[0].action_space.shape[0]
    features = obs_dim - cfg.absorbing
    obs_normalizer = ObservationNormalizer(
        features, max_count=cfg.obs_norm_steps, members=members, absorbing=cfg.absorbing
    ).to(device)
    learner = make_learner(cfg, obs_dim, envs[0].action_space, obs_normalizer, device, gens)
    collector = Collector(envs, device)
    # the learner's reward, whichever it is, divided by the running std of its return
    scaler = ReturnScaler(learner.gamma, members) if cfg.reward.normalize else None
    if cfg.reward.shape is None:  # the environment's reward: no discriminator, no experts
        anchors = demonstrations.anchors(cfg.env.name, cfg.demonstrations.root)
        return Parts(
            collector, eval_envs, obs_normalizer, learner, None, None, EnvironmentReward(scaler),
            anchors, gens,
        )  # fmt: skip

    recorded, columns = recorded_features(cfg.env)  # what the demonstrations hold of it
    experts = [
        demonstrations.load_for_run(c, recorded, action_dim, columns).to(device) for c in cfgs
    ]
    schedules = {discriminator_schedules(cfg.discriminator, len(e)) for e in experts}
    if len(schedules) > 1:  # members step in lockstep
        raise ConfigError(
            f"the members' expert data ({sorted({len(e) for e in experts})} samples) give them "
            "different discriminator schedules: train them in separate populations"
        )
    d_cfg = cfg.discriminator
    discriminator = Discriminator(
        obs_dim, action_dim, obs_normalizer if d_cfg.normalize_observations else None,
        d_cfg.name, d_cfg.hidden_sizes, d_cfg.lr, d_cfg.gradient_penalty, d_cfg.critic_squash,
        gens,
    ).to(device)  # fmt: skip
    instances: dict[str, object] = {}  # one function per distinct shape config
    shapes = [
        instances.setdefault(OmegaConf.to_yaml(c.reward.shape), instantiate(c.reward.shape))
        for c in cfgs
    ]
    absorbing = absorbing_sample(obs_dim, action_dim, members, device) if cfg.absorbing else None
    reward_fn = DiscriminatorReward(shapes, discriminator, scaler, absorbing)
    return Parts(
        collector, eval_envs, obs_normalizer, learner, discriminator, experts, reward_fn,
        experts[0].metadata, gens,
    )  # fmt: skip
