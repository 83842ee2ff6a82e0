"""The Pi3 image encoder: a DINOv2 ViT with register tokens (ViT-L/14 with 4 registers at
full size).

Each frame becomes a grid of patch tokens. A class token and the learned positional embedding
(trained on a square grid, resized bicubically with antialiasing to the frame's patch grid)
are added, the register tokens are inserted after the class token, and only the patch tokens
after the final LayerNorm go on to the decoder.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812 (the torch convention)
from torch import nn

from forestfuel_core.reconstruction.pi3.layers import Block, layer_norm


class PatchEmbed(nn.Module):
    """Non-overlapping patch_size x patch_size patches -> dim-channel tokens (row-major)."""

    def __init__(self, patch_size: int, dim: int):
        super().__init__()
        self.proj = nn.Conv2d(3, dim, kernel_size=patch_size, stride=patch_size)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.proj(images).flatten(2).transpose(1, 2)


class DinoV2Encoder(nn.Module):
    def __init__(
        self,
        dim: int,
        depth: int,
        num_heads: int,
        patch_size: int,
        num_registers: int,
        pos_grid: int,
    ):
        super().__init__()
        self.patch_size = patch_size
        self.pos_grid = pos_grid
        self.num_registers = num_registers
        self.cls_token = nn.Parameter(torch.zeros(1, 1, dim))
        self.pos_embed = nn.Parameter(torch.zeros(1, 1 + pos_grid * pos_grid, dim))
        self.register_tokens = nn.Parameter(torch.zeros(1, num_registers, dim))
        self.patch_embed = PatchEmbed(patch_size, dim)
        self.blocks = nn.ModuleList(Block(dim, num_heads, layer_scale=True) for _ in range(depth))
        self.norm = layer_norm(dim)

    def interpolated_pos_embed(self, grid_h: int, grid_w: int) -> torch.Tensor:
        """(1, 1 + grid_h * grid_w, dim): class position, then the patch grid row-major."""
        pos = self.pos_embed.float()
        if (grid_h, grid_w) == (self.pos_grid, self.pos_grid):
            return pos
        dim = pos.shape[-1]
        grid = pos[:, 1:].reshape(1, self.pos_grid, self.pos_grid, dim).permute(0, 3, 1, 2)
        grid = F.interpolate(
            grid, size=(grid_h, grid_w), mode="bicubic", antialias=True, align_corners=False
        )
        grid = grid.permute(0, 2, 3, 1).reshape(1, grid_h * grid_w, dim)
        return torch.cat([pos[:, :1], grid], dim=1)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """images: (F, 3, H, W) normalised; returns patch tokens (F, H/p * W/p, dim)."""
        frames, _, height, width = images.shape
        x = self.patch_embed(images)
        x = torch.cat([self.cls_token.expand(frames, -1, -1), x], dim=1)
        pos = self.interpolated_pos_embed(height // self.patch_size, width // self.patch_size)
        x = x + pos.to(x.dtype)
        x = torch.cat([x[:, :1], self.register_tokens.expand(frames, -1, -1), x[:, 1:]], dim=1)
        for block in self.blocks:
            x = block(x)
        return self.norm(x)[:, 1 + self.num_registers :]
