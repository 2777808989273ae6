"""The fully convolutional backbone shared by pick and place: a small U-Net.

Every output pixel is an action value (pick) or a feature vector (place) for that pixel of the
rendered view, so the network must keep full input resolution and translation equivariance.
Widths are small on purpose: it runs over 121 views of 160 x 320 on two CPU cores.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class FCNConfig:
    in_channels: int = 5  # RGB, normalised depth, slope (mira_policy.inputs)
    out_channels: int = 1
    base_width: int = 8  # channels at full resolution; doubled per level
    levels: int = 3  # resolution levels (levels - 1 poolings)
    # Which channels of the view inputs it reads (None: all of them), so that the pick and the
    # Transport can read different depth channels of one input tensor (mira_policy.inputs).
    input_channels: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if self.input_channels is not None and len(self.input_channels) != self.in_channels:
            raise ValueError(f"reads channels {self.input_channels}, but in_channels is {self.in_channels}")


def _block(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, 3, padding=1),
        nn.ReLU(inplace=True),
        nn.Conv2d(c_out, c_out, 3, padding=1),
        nn.ReLU(inplace=True),
    )


class FCN(nn.Module):
    """U-Net: (B, in_channels, H, W) -> (B, out_channels, H, W), any H, W."""

    def __init__(self, config: FCNConfig = FCNConfig()):
        super().__init__()
        if config.levels < 1:
            raise ValueError("levels must be >= 1")
        self.config = config
        widths = [config.base_width * 2**i for i in range(config.levels)]
        self.down = nn.ModuleList()
        c_prev = config.in_channels
        for w in widths:
            self.down.append(_block(c_prev, w))
            c_prev = w
        self.up = nn.ModuleList(
            _block(widths[i + 1] + widths[i], widths[i]) for i in reversed(range(config.levels - 1))
        )
        self.head = nn.Conv2d(widths[0], config.out_channels, 1)

    @property
    def multiple(self) -> int:
        return 2 ** (self.config.levels - 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.config.input_channels is not None:
            x = x[:, list(self.config.input_channels)]
        h, w = x.shape[-2:]
        m = self.multiple
        pad_h, pad_w = (-h) % m, (-w) % m
        if pad_h or pad_w:  # replicate so the border does not look like an edge
            x = F.pad(x, (0, pad_w, 0, pad_h), mode="replicate")
        skips = []
        for i, block in enumerate(self.down):
            if i > 0:
                x = F.max_pool2d(x, 2)
            x = block(x)
            skips.append(x)
        for block, skip in zip(self.up, reversed(skips[:-1])):
            x = F.interpolate(x, scale_factor=2.0, mode="nearest")
            x = block(torch.cat([x, skip], dim=1))
        return self.head(x)[..., :h, :w]


def parameter_count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
