"""Q-networks: an MLP torso with a plain or a dueling head (Wang et al. 2016).

Dueling: Q(s, a) = V(s) + A(s, a) − mean_a A(s, a); the mean (not max) keeps the split
identifiable and is what the paper's D3QN uses. Both heads export to plain ONNX ops.
"""

from __future__ import annotations

import torch
from torch import nn


class QNetwork(nn.Module):
    """obs (B, obs_size) float32 → Q-values (B, n_actions)."""

    def __init__(self, obs_size: int, n_actions: int, hidden: tuple[int, ...] = (256, 256),
                 dueling: bool = False) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = obs_size
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        self.torso = nn.Sequential(*layers)
        self.dueling = dueling
        if dueling:
            self.value = nn.Linear(width, 1)
            self.advantage = nn.Linear(width, n_actions)
        else:
            self.head = nn.Linear(width, n_actions)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        z = self.torso(obs)
        if not self.dueling:
            return self.head(z)  # type: ignore[no-any-return]
        adv = self.advantage(z)
        return self.value(z) + adv - adv.mean(dim=1, keepdim=True)  # type: ignore[no-any-return]
