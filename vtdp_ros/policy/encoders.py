"""Observation encoders: DP3-style point encoders, a proprioception MLP and a small torch image CNN."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def mlp(widths: list[int], layer_norm: bool = True) -> nn.Sequential:
    """Linear (+LayerNorm) + ReLU per width pair."""
    layers: list[nn.Module] = []
    for a, b in zip(widths[:-1], widths[1:], strict=True):
        layers += [nn.Linear(a, b)] + ([nn.LayerNorm(b)] if layer_norm else []) + [nn.ReLU()]
    return nn.Sequential(*layers)


class PointEncoder(nn.Module):
    """DP3 encoder: per-point MLP, max-pool over points, projection (B, N, C) -> (B, out)."""

    def __init__(self, in_channels: int, widths: tuple[int, ...], out_dim: int) -> None:
        super().__init__()
        self.point_mlp = mlp([in_channels, *widths])
        self.project = nn.Sequential(nn.Linear(widths[-1], out_dim), nn.LayerNorm(out_dim))

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        return self.project(self.point_mlp(points).max(dim=-2).values)


class StateEncoder(nn.Module):
    """Proprioception MLP (B, D) -> (B, out)."""

    def __init__(self, in_dim: int, widths: tuple[int, ...], out_dim: int) -> None:
        super().__init__()
        self.net = nn.Sequential(mlp([in_dim, *widths]), nn.Linear(widths[-1], out_dim))

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return self.net(state)


class ResidualBlock(nn.Module):
    def __init__(self, in_ch: int, out_ch: int, stride: int) -> None:
        super().__init__()
        groups = max(1, out_ch // 16)
        self.conv1 = nn.Conv2d(in_ch, out_ch, 3, stride, 1, bias=False)
        self.norm1 = nn.GroupNorm(groups, out_ch)
        self.conv2 = nn.Conv2d(out_ch, out_ch, 3, 1, 1, bias=False)
        self.norm2 = nn.GroupNorm(groups, out_ch)
        self.skip = (nn.Identity() if in_ch == out_ch and stride == 1
                     else nn.Sequential(nn.Conv2d(in_ch, out_ch, 1, stride, bias=False), nn.GroupNorm(groups, out_ch)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.norm1(self.conv1(x)))
        return F.relu(self.norm2(self.conv2(y)) + self.skip(x))


class SpatialSoftmax(nn.Module):
    """(B, C, H, W) -> (B, 2C) expected image coordinates of each channel's softmax (robomimic-style)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, c, h, w = x.shape
        attention = torch.softmax(x.reshape(b, c, h * w), dim=-1)
        ys = torch.linspace(-1.0, 1.0, h, device=x.device, dtype=x.dtype)
        xs = torch.linspace(-1.0, 1.0, w, device=x.device, dtype=x.dtype)
        grid_y, grid_x = torch.meshgrid(ys, xs, indexing="ij")
        ex = (attention * grid_x.reshape(1, 1, -1)).sum(-1)
        ey = (attention * grid_y.reshape(1, 1, -1)).sum(-1)
        return torch.cat([ex, ey], dim=-1)


class ImageEncoder(nn.Module):
    """ResNet-ish CNN with GroupNorm and a spatial-softmax head: (B, 3, H, W) in [-1, 1] -> (B, out).
    Written in torch because torchvision does not install beside the pinned torch."""

    def __init__(self, channels: tuple[int, ...], out_dim: int) -> None:
        super().__init__()
        stem = channels[0]
        self.stem = nn.Sequential(nn.Conv2d(3, stem, 5, 2, 2, bias=False), nn.GroupNorm(max(1, stem // 16), stem),
                                  nn.ReLU())
        blocks = []
        for a, b in zip((stem, *channels[:-1]), channels, strict=True):
            blocks.append(ResidualBlock(a, b, 1 if a == b else 2))
        self.blocks = nn.Sequential(*blocks)
        self.keypoints = SpatialSoftmax()
        self.project = nn.Sequential(nn.Linear(2 * channels[-1], out_dim), nn.LayerNorm(out_dim))

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.project(self.keypoints(self.blocks(self.stem(image))))
