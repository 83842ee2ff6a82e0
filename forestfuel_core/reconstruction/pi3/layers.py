"""Transformer building blocks of Pi3: attention with optional qk-norm and 2-D RoPE, MLP,
LayerScale and the pre-norm residual block.

Module and parameter names follow the official checkpoint (`norm1`, `attn.qkv`, `ls1.gamma`,
...), so its state dict loads without renaming.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812 (the torch convention)
from torch import nn

LAYER_NORM_EPS = 1e-6


def layer_norm(dim: int) -> nn.LayerNorm:
    return nn.LayerNorm(dim, eps=LAYER_NORM_EPS)


class RoPE2D:
    """2-D rotary position embedding over (row, column) token positions.

    The first half of each head's channels rotates with the row index, the second half with
    the column index; within a half, channel k pairs with channel k + half/2 and turns at
    frequency base^(-2k / half). Positions are small non-negative integers.
    """

    def __init__(self, base: float = 100.0):
        self.base = float(base)

    def _tables(
        self, half_dim: int, n_positions: int, device: torch.device, dtype: torch.dtype
    ) -> tuple[torch.Tensor, torch.Tensor]:
        exponents = torch.arange(0, half_dim, 2, device=device).float() / half_dim
        inv_freq = 1.0 / (self.base**exponents)
        angles = torch.arange(n_positions, device=device, dtype=torch.float32)[:, None] * inv_freq
        angles = torch.cat([angles, angles], dim=-1)
        return angles.cos().to(dtype), angles.sin().to(dtype)

    @staticmethod
    def _rotate(
        x: torch.Tensor, positions: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor
    ) -> torch.Tensor:
        cos = cos[positions][:, None]
        sin = sin[positions][:, None]
        first, second = x.chunk(2, dim=-1)
        return x * cos + torch.cat([-second, first], dim=-1) * sin

    def __call__(self, x: torch.Tensor, positions: torch.Tensor) -> torch.Tensor:
        """x: (B, heads, tokens, head_dim); positions: (B, tokens, 2) integer (row, column)."""
        half_dim = x.shape[-1] // 2
        cos, sin = self._tables(half_dim, int(positions.max()) + 1, x.device, x.dtype)
        rows, cols = x.chunk(2, dim=-1)
        rows = self._rotate(rows, positions[..., 0], cos, sin)
        cols = self._rotate(cols, positions[..., 1], cos, sin)
        return torch.cat([rows, cols], dim=-1)


class Attention(nn.Module):
    """Multi-head self-attention with a fused qkv projection.

    qk_norm: LayerNorm over each head's query and key channels (Pi3 decoder).
    rope: rotary position embedding applied to queries and keys when positions are given.
    The kernel is whatever `scaled_dot_product_attention` picks (flash or memory-efficient
    on long sequences), never a forced MATH path that would materialise the attention matrix.
    """

    def __init__(self, dim: int, num_heads: int, qk_norm: bool = False, rope: RoPE2D | None = None):
        super().__init__()
        self.num_heads = num_heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        if qk_norm:
            self.q_norm = layer_norm(dim // num_heads)
            self.k_norm = layer_norm(dim // num_heads)
        self.qk_norm = qk_norm
        self.rope = rope

    def forward(self, x: torch.Tensor, positions: torch.Tensor | None = None) -> torch.Tensor:
        batch, tokens, dim = x.shape
        qkv = self.qkv(x).reshape(batch, tokens, 3, self.num_heads, dim // self.num_heads)
        q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)
        if self.qk_norm:
            q = self.q_norm(q).to(v.dtype)
            k = self.k_norm(k).to(v.dtype)
        if self.rope is not None and positions is not None:
            q = self.rope(q, positions)
            k = self.rope(k, positions)
        out = F.scaled_dot_product_attention(q, k, v)
        return self.proj(out.transpose(1, 2).reshape(batch, tokens, dim))


class Mlp(nn.Module):
    """Linear, exact (erf) GELU, linear."""

    def __init__(self, dim: int, hidden_dim: int):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden_dim)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden_dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


class LayerScale(nn.Module):
    """Per-channel learned scale of a residual branch."""

    def __init__(self, dim: int):
        super().__init__()
        self.gamma = nn.Parameter(torch.ones(dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.gamma


class Block(nn.Module):
    """Pre-norm transformer block: x + ls1(attn(norm1(x))), then x + ls2(mlp(norm2(x)))."""

    def __init__(
        self,
        dim: int,
        num_heads: int,
        layer_scale: bool,
        qk_norm: bool = False,
        rope: RoPE2D | None = None,
        mlp_ratio: int = 4,
    ):
        super().__init__()
        self.norm1 = layer_norm(dim)
        self.attn = Attention(dim, num_heads, qk_norm=qk_norm, rope=rope)
        self.ls1 = LayerScale(dim) if layer_scale else nn.Identity()
        self.norm2 = layer_norm(dim)
        self.mlp = Mlp(dim, mlp_ratio * dim)
        self.ls2 = LayerScale(dim) if layer_scale else nn.Identity()

    def forward(self, x: torch.Tensor, positions: torch.Tensor | None = None) -> torch.Tensor:
        x = x + self.ls1(self.attn(self.norm1(x), positions))
        return x + self.ls2(self.mlp(self.norm2(x)))
