"""The Pi3 network (Wang et al. 2025, "pi^3: scalable permutation-equivariant visual geometry
learning"): frames in, per-pixel camera-frame points, confidence and camera poses out.

A clean-room implementation whose state dict matches the official checkpoint
(`yyfz233/Pi3`, 1,210 tensors) key for key, so that checkpoint loads with strict=True.
Poses are camera-to-world with OpenCV axes, in an arbitrary frame and arbitrary scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from forestfuel_core.reconstruction.pi3.encoder import DinoV2Encoder
from forestfuel_core.reconstruction.pi3.heads import CameraHead, PixelHead, TransformerDecoder
from forestfuel_core.reconstruction.pi3.layers import Block, RoPE2D

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class Pi3Config:
    """Sizes of the network. The defaults are the official model; tests use tiny ones."""

    patch_size: int = 14
    dim: int = 1024
    """Width of the encoder and the decoder trunk."""
    encoder_depth: int = 24
    encoder_heads: int = 16
    encoder_registers: int = 4
    pos_grid: int = 37
    """Side of the square patch grid the encoder's positional embedding was trained on."""
    decoder_depth: int = 36
    decoder_heads: int = 16
    frame_registers: int = 5
    head_dim: int = 1024
    head_depth: int = 5
    head_heads: int = 16
    camera_dim: int = 512
    rope_base: float = 100.0


@dataclass
class Pi3Output:
    """Per frame, for input (B, N, 3, H, W):

    points: (B, N, H, W, 3) world points (camera_poses applied to local_points).
    local_points: (B, N, H, W, 3) camera-frame points (x*z, y*z, z), z = exp(raw depth).
    conf_logits: (B, N, H, W, 1) confidence before the sigmoid.
    camera_poses: (B, N, 4, 4) camera-to-world.
    """

    points: torch.Tensor
    local_points: torch.Tensor
    conf_logits: torch.Tensor
    camera_poses: torch.Tensor

    @property
    def confidence(self) -> torch.Tensor:
        """(B, N, H, W) confidence in (0, 1)."""
        return torch.sigmoid(self.conf_logits[..., 0])


class Pi3(nn.Module):
    """forward(images (B, N, 3, H, W) RGB in [0, 1], H and W multiples of patch_size)."""

    def __init__(self, config: Pi3Config | None = None):
        super().__init__()
        config = config or Pi3Config()
        self.config = config
        self.rope = RoPE2D(config.rope_base)
        self.encoder = DinoV2Encoder(
            config.dim,
            config.encoder_depth,
            config.encoder_heads,
            config.patch_size,
            config.encoder_registers,
            config.pos_grid,
        )
        self.decoder = nn.ModuleList(
            Block(config.dim, config.decoder_heads, layer_scale=True, qk_norm=True, rope=self.rope)
            for _ in range(config.decoder_depth)
        )
        self.register_token = nn.Parameter(torch.zeros(1, 1, config.frame_registers, config.dim))

        def head_decoder(out_dim: int) -> TransformerDecoder:
            return TransformerDecoder(
                2 * config.dim,
                config.head_dim,
                config.head_depth,
                config.head_heads,
                out_dim,
                self.rope,
            )

        self.point_decoder = head_decoder(config.head_dim)
        self.point_head = PixelHead(config.head_dim, config.patch_size, 3)
        self.conf_decoder = head_decoder(config.head_dim)
        self.conf_head = PixelHead(config.head_dim, config.patch_size, 1)
        self.camera_decoder = head_decoder(config.camera_dim)
        self.camera_head = CameraHead(config.camera_dim)
        self.register_buffer("image_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1))
        self.register_buffer("image_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1))

    def token_positions(self, grid_h: int, grid_w: int, device: torch.device) -> torch.Tensor:
        """(registers + grid_h * grid_w, 2) integer (row, column): patches at (y + 1, x + 1)
        row-major, the frame's register tokens at (0, 0)."""
        rows = torch.arange(grid_h, device=device).repeat_interleave(grid_w)
        cols = torch.arange(grid_w, device=device).repeat(grid_h)
        patches = torch.stack([rows, cols], dim=-1) + 1
        registers = torch.zeros(self.config.frame_registers, 2, dtype=patches.dtype, device=device)
        return torch.cat([registers, patches], dim=0)

    def decode(
        self, tokens: torch.Tensor, batch: int, frames: int, positions: torch.Tensor
    ) -> torch.Tensor:
        """Alternating frame-wise (even blocks) and global (odd blocks) attention.

        tokens: (B*N, patches, dim); returns (B*N, registers + patches, 2*dim), the outputs
        of the last two blocks side by side.
        """
        dim = tokens.shape[-1]
        registers = self.register_token.expand(batch, frames, -1, -1).reshape(
            batch * frames, -1, dim
        )
        hidden = torch.cat([registers.to(tokens.dtype), tokens], dim=1)
        n_tokens = hidden.shape[1]
        frame_pos = positions.expand(batch * frames, -1, -1)
        global_pos = positions.repeat(1, frames, 1).expand(batch, -1, -1)
        last_two = []
        for i, block in enumerate(self.decoder):
            if i % 2 == 0:
                hidden = block(hidden.reshape(batch * frames, n_tokens, dim), frame_pos)
            else:
                hidden = block(hidden.reshape(batch, frames * n_tokens, dim), global_pos)
            if i >= len(self.decoder) - 2:
                last_two.append(hidden.reshape(batch * frames, n_tokens, dim))
        return torch.cat(last_two, dim=-1)

    def forward(self, images: torch.Tensor) -> Pi3Output:
        batch, frames, _, height, width = images.shape
        patch = self.config.patch_size
        if height % patch or width % patch:
            raise ValueError(f"image size {width}x{height} is not a multiple of {patch}")
        grid_h, grid_w = height // patch, width // patch
        images = (images - self.image_mean) / self.image_std
        tokens = self.encoder(images.reshape(batch * frames, 3, height, width))
        positions = self.token_positions(grid_h, grid_w, images.device)[None]
        hidden = self.decode(tokens, batch, frames, positions)
        frame_pos = positions.expand(batch * frames, -1, -1)
        first = self.config.frame_registers
        point_tokens = self.point_decoder(hidden, frame_pos)[:, first:]
        conf_tokens = self.conf_decoder(hidden, frame_pos)[:, first:]
        camera_tokens = self.camera_decoder(hidden, frame_pos)[:, first:]

        with torch.autocast(device_type=images.device.type, enabled=False):
            raw = self.point_head(point_tokens.float(), grid_h, grid_w)
            xy, log_z = raw.split([2, 1], dim=-1)
            z = torch.exp(log_z)
            local_points = torch.cat([xy * z, z], dim=-1)
            conf = self.conf_head(conf_tokens.float(), grid_h, grid_w)
            poses = self.camera_head(camera_tokens.float())
            points = (
                torch.einsum("fij,fhwj->fhwi", poses[:, :3, :3], local_points)
                + poses[:, None, None, :3, 3]
            )

        def frames_first(t: torch.Tensor) -> torch.Tensor:
            return t.reshape(batch, frames, *t.shape[1:])

        return Pi3Output(
            points=frames_first(points),
            local_points=frames_first(local_points),
            conf_logits=frames_first(conf),
            camera_poses=frames_first(poses),
        )
