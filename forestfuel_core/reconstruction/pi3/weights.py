"""Pi3 weights: where they come from, how they are checked and loaded.

Only safetensors files are read (never pickles). The official checkpoint is
`model.safetensors` of the Hugging Face repository `yyfz233/Pi3` (about 3.8 GB, fp32); its
weights are licensed CC BY-NC 4.0 (non-commercial use, attribution), unlike ForestFuel itself.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable
from pathlib import Path

import torch

from forestfuel_core.errors import InputError
from forestfuel_core.reconstruction.pi3.model import IMAGENET_MEAN, IMAGENET_STD, Pi3, Pi3Config

HUB_REPO_ID = "yyfz233/Pi3"
HUB_FILENAME = "model.safetensors"
LICENCE_NOTICE = (
    "The Pi3 weights (huggingface.co/yyfz233/Pi3) are licensed CC BY-NC 4.0 by their authors: "
    "non-commercial use only, with attribution (Wang et al. 2025, pi^3). ForestFuel's own "
    "licence does not cover them. The download is about 3.8 GB."
)
HOW_TO_GET = (
    "run `forestfuel weights download pi3` (3.8 GB, CC BY-NC 4.0 licence), or point "
    "`reconstruction.weights` in the config (or --weights) at a local model.safetensors; "
    "the mvs backend (--backend mvs) needs no weights"
)


def expected_shapes(config: Pi3Config | None = None) -> dict[str, tuple[int, ...]]:
    """State-dict key -> shape of the architecture (without allocating it)."""
    with torch.device("meta"):
        model = Pi3(config)
    return {key: tuple(t.shape) for key, t in model.state_dict().items()}


def verify_weights_file(path: str | Path, config: Pi3Config | None = None) -> int:
    """Check that `path` is a safetensors file with exactly the architecture's keys, shapes and
    floating-point tensors; return its number of parameters. Reads only the header
    (safetensors itself refuses a file shorter than its header says, e.g. a cut download)."""
    from safetensors import safe_open

    path = Path(path)
    if path.suffix != ".safetensors":
        raise InputError(
            "Pi3 weights must be a .safetensors file (pickled checkpoints such as "
            ".pth/.bin are never loaded)",
            path,
        )
    if not path.is_file():
        raise InputError(f"Pi3 weights not found; {HOW_TO_GET}", path)
    shapes = expected_shapes(config)
    try:
        with safe_open(str(path), framework="pt") as f:
            found = {
                key: (tuple(f.get_slice(key).get_shape()), f.get_slice(key).get_dtype())
                for key in f.keys()  # noqa: SIM118 (safe_open is not a mapping)
            }
    except Exception as exc:  # safetensors raises its own error types for corrupt headers
        raise InputError(f"not a readable safetensors file ({exc})", path) from exc
    missing = sorted(set(shapes) - set(found))
    unexpected = sorted(set(found) - set(shapes))
    if missing or unexpected:
        raise InputError(
            f"not a Pi3 checkpoint: {len(missing)} missing keys "
            f"{missing[:3]}, {len(unexpected)} unexpected keys {unexpected[:3]}",
            path,
        )
    for key, (shape, dtype) in found.items():
        if shape != shapes[key]:
            raise InputError(f"shape {list(shape)}, expected {list(shapes[key])}", path, key)
        if dtype not in ("F32", "F16", "BF16"):
            raise InputError(f"dtype {dtype}, expected a floating-point tensor", path, key)
    return sum(torch.Size(shape).numel() for shape, _ in found.values())


def load_pi3(
    path: str | Path, device: str | torch.device = "cpu", config: Pi3Config | None = None
) -> Pi3:
    """The network with the weights of a checked safetensors file, in eval mode, fp32."""
    from safetensors.torch import load_file

    verify_weights_file(path, config)
    with torch.device("meta"):
        model = Pi3(config)
    state = {key: t.float() for key, t in load_file(str(path)).items()}
    model.load_state_dict(state, strict=True, assign=True)
    return model.requires_grad_(False).eval().to(device)


def resolve_weights_path(configured: str = "") -> Path:
    """The weights file to use: `configured` (config `reconstruction.weights` or --weights)
    when given, else the copy `forestfuel weights download pi3` put in the user cache."""
    if configured:
        path = Path(configured).expanduser()
        if not path.is_file():
            raise InputError(f"Pi3 weights not found; {HOW_TO_GET}", path, "reconstruction.weights")
        return path
    from huggingface_hub import try_to_load_from_cache

    cached = try_to_load_from_cache(HUB_REPO_ID, HUB_FILENAME)
    if isinstance(cached, str) and Path(cached).is_file():
        return Path(cached)
    raise InputError(
        f"no Pi3 weights configured or downloaded; {HOW_TO_GET}", field="reconstruction.weights"
    )


def weights_available(configured: str = "") -> bool:
    """Whether `resolve_weights_path(configured)` finds a file (backend "auto" picks pilong
    then). Does not check the file's contents."""
    try:
        resolve_weights_path(configured)
    except InputError:
        return False
    return True


def download_pi3_weights(force: bool = False, config: Pi3Config | None = None) -> Path:
    """Fetch the official checkpoint into the Hugging Face user cache and check it."""
    from huggingface_hub import hf_hub_download

    try:
        path = Path(hf_hub_download(HUB_REPO_ID, HUB_FILENAME, force_download=force))
    except Exception as exc:  # network, authentication or disk errors from the hub client
        raise InputError(f"download of {HUB_REPO_ID}/{HUB_FILENAME} failed: {exc}") from exc
    verify_weights_file(path, config)
    return path


# --- The synthetic-weight rule of the parity fixture (tests/data/pi3/README.md) ---

_LAYER_NORM_SUFFIXES = (
    "norm.weight",
    "norm1.weight",
    "norm2.weight",
    "q_norm.weight",
    "k_norm.weight",
)


def synthetic_weight_(key: str, tensor: torch.Tensor) -> None:
    """Overwrite `tensor` in place with the fixture's deterministic value for `key`.

    A CPU generator seeded with CRC32(key) draws randn(shape); ImageNet constants for the
    normalisation buffers, 1 + 0.05 randn for LayerNorm weights, 0.1 + 0.01 randn for
    LayerScale, 0.01 randn for biases, 0.02 randn for everything else.
    """
    generator = torch.Generator().manual_seed(zlib.crc32(key.encode()))
    torch.randn(tensor.shape, generator=generator, dtype=torch.float32, out=tensor)
    if key.endswith("image_mean"):
        tensor.copy_(torch.tensor(IMAGENET_MEAN).view(tensor.shape))
    elif key.endswith("image_std"):
        tensor.copy_(torch.tensor(IMAGENET_STD).view(tensor.shape))
    elif tensor.dim() == 1 and key.endswith(_LAYER_NORM_SUFFIXES):
        tensor.mul_(0.05).add_(1.0)
    elif key.endswith("gamma"):
        tensor.mul_(0.01).add_(0.1)
    elif key.endswith(".bias"):
        tensor.mul_(0.01)
    else:
        tensor.mul_(0.02)


def synthetic_pi3(
    config: Pi3Config | None = None, on_tensor: Callable[[str, torch.Tensor], None] | None = None
) -> Pi3:
    """A CPU fp32 model filled by the synthetic rule, written straight into its parameters
    (no second copy of the weights is ever held). `on_tensor(key, tensor)` sees each one."""
    with torch.device("meta"):
        model = Pi3(config)
    model.to_empty(device="cpu")
    with torch.no_grad():
        for key, tensor in model.state_dict().items():
            synthetic_weight_(key, tensor)
            if on_tensor is not None:
                on_tensor(key, tensor)
    return model.requires_grad_(False).eval()
