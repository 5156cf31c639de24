"""The Gaussian MLP policy of REINFORCE and A2C, its MLP, and a seeding helper."""

from __future__ import annotations

import random

import numpy as np
import torch
from torch import nn


def seed_everything(seed: int) -> None:
    """Seed Python's ``random``, numpy's global RNG and torch's global RNG."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def mlp(in_dim: int, out_dim: int, hidden_size: int) -> nn.Sequential:
    """Three linear layers with tanh between them: in -> hidden -> hidden -> out."""
    return nn.Sequential(
        nn.Linear(in_dim, hidden_size),
        nn.Tanh(),
        nn.Linear(hidden_size, hidden_size),
        nn.Tanh(),
        nn.Linear(hidden_size, out_dim),
    )


class GaussianMLPPolicy(nn.Module):
    """Diagonal Gaussian policy: MLP mean and a state-independent learnable log std."""

    def __init__(self, obs_dim: int, act_dim: int, hidden_size: int = 64, log_std_init: float = 0.0) -> None:
        super().__init__()
        self.mean = mlp(obs_dim, act_dim, hidden_size)
        self.log_std = nn.Parameter(torch.full((act_dim,), float(log_std_init)))

    def distribution(self, obs: torch.Tensor) -> torch.distributions.Normal:
        """The action distribution for a batch of observations (n, obs_dim)."""
        return torch.distributions.Normal(self.mean(obs), self.log_std.exp().expand(obs.shape[0], -1))

    def log_prob(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """log pi(a|s), summed over action dimensions: shape (n,)."""
        return self.distribution(obs).log_prob(actions).sum(-1)

    def entropy(self, obs: torch.Tensor) -> torch.Tensor:
        """Entropy of pi(.|s), summed over action dimensions: shape (n,)."""
        return self.distribution(obs).entropy().sum(-1)

    def sample(self, obs: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """Draw a ~ N(mean(s), std^2) using the given generator (not torch's global RNG)."""
        mean = self.mean(obs)
        noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        return mean + self.log_std.exp() * noise
