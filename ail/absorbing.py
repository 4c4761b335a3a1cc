"""Absorbing states (Kostrikov et al.'s DAC), `absorbing=true`: an episode that terminates (not
one the time limit truncates) goes on in an absorbing state s_a, whose reward the
discriminator learns like any other state's.

Observations gain one trailing indicator feature, 0 for every real state; s_a is all zeros with
the indicator at 1, and its action is the zero action (DAC). The pieces live where their data
does, each switched by the same flag:
- the envs append the indicator (`IndicatorObservation`), so collection, acting and evaluation
  see real states with indicator 0 and never s_a;
- the expert data gain one (s_a, 0) sample per trajectory that terminated
  (`ail.demonstrations.load`), subsampled like every transition, and the policy data one per
  terminated step: PPO's rollout and TD3's replay buffer hold them as virtual rows (indices
  past the real ones, all standing for s_a), so s_a weighs the same per termination on both
  sides;
- TD3 (as DAC): a terminal transition's next state is s_a and it is not done, and the
  transitions s_a -> s_a are sampled too, so Q(s_a) is learned from r(s_a);
- PPO: a terminated step bootstraps from the absorbing state's value, the geometric sum of its
  reward r(s_a) / (1 - gamma) (see `ail.ppo.PPO.advantages`);
- the observation normalizer passes the indicator through and maps s_a to itself.
"""

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict


class IndicatorObservation(gym.ObservationWrapper):
    """Every observation with the absorbing indicator appended, at 0 (a real state)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        space = env.observation_space
        self.observation_space = gym.spaces.Box(
            np.append(space.low, 0.0).astype(space.dtype),
            np.append(space.high, 1.0).astype(space.dtype),
            dtype=space.dtype,
        )

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return np.append(observation, np.zeros(1, observation.dtype))


def absorbing_state(obs_dim: int, device: torch.device | None = None) -> torch.Tensor:
    """s_a for observations of `obs_dim` features, the indicator included: zeros, then 1."""
    state = torch.zeros(obs_dim, device=device)
    state[-1] = 1.0
    return state


def absorbing_sample(
    obs_dim: int, action_dim: int, members: int, device: torch.device | None = None
) -> TensorDict:
    """Each member's absorbing sample, (s_a, zero action), as a TensorDict [members, 1]."""
    return TensorDict(
        {
            "observation": absorbing_state(obs_dim, device).expand(members, 1, -1),
            "action": torch.zeros(members, 1, action_dim, device=device),
        },
        batch_size=[members, 1],
    )
