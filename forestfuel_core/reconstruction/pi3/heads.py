"""Pi3 output heads: per-pixel maps from patch tokens, and the camera pose head."""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812 (the torch convention)
from torch import nn

from forestfuel_core.reconstruction.pi3.layers import Block, RoPE2D


class TransformerDecoder(nn.Module):
    """Linear projection, a few RoPE transformer blocks (no LayerScale, no qk-norm), linear out."""

    def __init__(
        self, in_dim: int, dim: int, depth: int, num_heads: int, out_dim: int, rope: RoPE2D
    ):
        super().__init__()
        self.projects = nn.Linear(in_dim, dim)
        self.blocks = nn.ModuleList(
            Block(dim, num_heads, layer_scale=False, rope=rope) for _ in range(depth)
        )
        self.linear_out = nn.Linear(dim, out_dim)

    def forward(self, hidden: torch.Tensor, positions: torch.Tensor) -> torch.Tensor:
        hidden = self.projects(hidden)
        for block in self.blocks:
            hidden = block(hidden, positions)
        return self.linear_out(hidden)


class PixelHead(nn.Module):
    """Each patch token -> its patch_size x patch_size pixels of `channels` values.

    The linear output is laid out channel-major, then pixel row, then pixel column
    (the order `pixel_shuffle` expects).
    """

    def __init__(self, dim: int, patch_size: int, channels: int):
        super().__init__()
        self.patch_size = patch_size
        self.proj = nn.Linear(dim, channels * patch_size * patch_size)

    def forward(self, tokens: torch.Tensor, grid_h: int, grid_w: int) -> torch.Tensor:
        """tokens: (F, grid_h * grid_w, dim) -> (F, H, W, channels)."""
        frames = tokens.shape[0]
        maps = self.proj(tokens).transpose(1, 2).reshape(frames, -1, grid_h, grid_w)
        return F.pixel_shuffle(maps, self.patch_size).permute(0, 2, 3, 1)


class ResidualMlp(nn.Module):
    """x + relu(W3 relu(W2 relu(W1 x)))."""

    def __init__(self, dim: int):
        super().__init__()
        self.res_conv1 = nn.Linear(dim, dim)
        self.res_conv2 = nn.Linear(dim, dim)
        self.res_conv3 = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.res_conv1(x))
        y = F.relu(self.res_conv2(y))
        return x + F.relu(self.res_conv3(y))


def rotation_from_9d(m: torch.Tensor) -> torch.Tensor:
    """(F, 9) -> (F, 3, 3) rotations: rows L2-normalised, then the nearest rotation (SVD) with
    the determinant forced to +1."""
    m = F.normalize(m.reshape(-1, 3, 3), p=2, dim=-1)
    u, _, vh = torch.linalg.svd(m)
    det = torch.det(u @ vh)
    u = torch.cat([u[..., :2], u[..., 2:] * det[:, None, None]], dim=-1)
    return u @ vh


class CameraHead(nn.Module):
    """Patch features -> camera-to-world pose: two residual MLPs per token, mean over the
    frame's patches, a 2-layer MLP, then a 3-vector translation and a 9-vector rotation."""

    def __init__(self, dim: int):
        super().__init__()
        self.res_conv = nn.ModuleList(ResidualMlp(dim) for _ in range(2))
        self.more_mlps = nn.Sequential(
            nn.Linear(dim, dim), nn.ReLU(), nn.Linear(dim, dim), nn.ReLU()
        )
        self.fc_t = nn.Linear(dim, 3)
        self.fc_rot = nn.Linear(dim, 9)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        """tokens: (F, patches, dim) -> (F, 4, 4) camera-to-world."""
        for block in self.res_conv:
            tokens = block(tokens)
        feat = self.more_mlps(tokens.mean(dim=1))
        pose = torch.zeros(feat.shape[0], 4, 4, dtype=feat.dtype, device=feat.device)
        pose[:, :3, :3] = rotation_from_9d(self.fc_rot(feat))
        pose[:, :3, 3] = self.fc_t(feat)
        pose[:, 3, 3] = 1.0
        return pose
