"""E_pick: per-pixel pick action values for each rendered view (higher = better; the paper's -E)."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from mira_policy.models.fcn import FCN, FCNConfig


@dataclass(frozen=True)
class PickConfig:
    fcn: FCNConfig = field(default_factory=lambda: FCNConfig(out_channels=1, base_width=8, levels=4))


class PickNet(nn.Module):
    """(V, C, H, W) view inputs -> (V, H, W) logits; one network shared by all views."""

    def __init__(self, config: PickConfig = PickConfig()):
        super().__init__()
        if config.fcn.out_channels != 1:
            raise ValueError("the pick FCN has one output channel")
        self.config = config
        self.fcn = FCN(config.fcn)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fcn(x)[:, 0]
