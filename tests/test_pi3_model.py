"""The Pi3 architecture at a tiny size (same code, random weights), its preprocessing, and
the weights path: safetensors checks, loading, the download command."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image
from safetensors.torch import save_file

from forestfuel_core.cli import main
from forestfuel_core.errors import InputError
from forestfuel_core.reconstruction.pi3 import Pi3, Pi3Config, weights
from forestfuel_core.reconstruction.pi3.inference import predict
from forestfuel_core.reconstruction.pi3.preprocess import frame_size, load_frames, target_size

TINY = Pi3Config(
    dim=32,
    encoder_depth=2,
    encoder_heads=2,
    pos_grid=5,
    decoder_depth=4,
    decoder_heads=2,
    head_dim=32,
    head_depth=1,
    head_heads=2,
    camera_dim=16,
)


def tiny_model(seed: int = 0) -> Pi3:
    torch.manual_seed(seed)
    model = Pi3(TINY).eval()
    with torch.no_grad():  # non-trivial LayerScale and tokens so every path matters
        for name, p in model.named_parameters():
            if name.endswith(("gamma", "token", "tokens", "pos_embed")):
                p.normal_(0.0, 0.5)
    return model


def test_output_shapes_and_valid_poses():
    images = torch.rand(2, 3, 3, 42, 56)
    with torch.no_grad():
        out = tiny_model()(images)
    assert out.points.shape == out.local_points.shape == (2, 3, 42, 56, 3)
    assert out.conf_logits.shape == (2, 3, 42, 56, 1)
    assert out.camera_poses.shape == (2, 3, 4, 4)
    rot = out.camera_poses[..., :3, :3]
    assert torch.allclose(rot @ rot.transpose(-1, -2), torch.eye(3).expand_as(rot), atol=1e-5)
    assert torch.allclose(torch.det(rot), torch.ones(2, 3), atol=1e-5)
    assert (out.local_points[..., 2] > 0).all()
    homogeneous = torch.cat([out.local_points, torch.ones_like(out.local_points[..., :1])], -1)
    world = torch.einsum("bnij,bnhwj->bnhwi", out.camera_poses, homogeneous)[..., :3]
    assert torch.allclose(world, out.points, atol=1e-5)
    assert ((out.confidence > 0) & (out.confidence < 1)).all()


def test_frames_are_permutation_equivariant_and_batches_independent():
    model = tiny_model()
    images = torch.rand(1, 4, 3, 28, 42)
    order = [2, 0, 3, 1]
    with torch.no_grad():
        out = model(images)
        permuted = model(images[:, order])
        batched = model(torch.cat([images, torch.rand(1, 4, 3, 28, 42)]))
    for name in ("points", "local_points", "conf_logits", "camera_poses"):
        assert torch.allclose(getattr(permuted, name), getattr(out, name)[:, order], atol=1e-5)
        assert torch.allclose(getattr(batched, name)[:1], getattr(out, name), atol=1e-5)


def test_frames_interact_through_global_attention():
    model = tiny_model()
    images = torch.rand(1, 3, 3, 28, 28)
    changed = images.clone()
    changed[:, 2] = torch.rand(3, 28, 28)
    with torch.no_grad():
        a, b = model(images), model(changed)
    assert not torch.allclose(a.local_points[:, 0], b.local_points[:, 0])


def test_image_size_must_be_a_multiple_of_the_patch():
    with pytest.raises(ValueError, match="multiple of 14"):
        tiny_model()(torch.rand(1, 1, 3, 30, 28))


def test_bfloat16_autocast_runs_trunk_in_bf16_and_heads_in_fp32():
    model = tiny_model()
    frames = (np.random.default_rng(0).random((3, 28, 42, 3)) * 255).astype(np.uint8)
    fp32 = predict(model, frames, torch.device("cpu"), "float32")
    bf16 = predict(model, frames, torch.device("cpu"), "bfloat16")
    assert bf16.points.dtype == np.float32 and bf16.c2w.dtype == np.float64
    assert np.isfinite(bf16.points).all()
    rel = np.linalg.norm(bf16.points - fp32.points) / np.linalg.norm(fp32.points)
    assert 0 < rel < 0.1


@pytest.mark.parametrize(
    ("size", "width", "expected"),
    [
        ((1920, 1080), 504, (504, 280)),
        ((1280, 720), 504, (504, 280)),
        ((4096, 2160), 504, (504, 266)),
        ((1000, 1000), 504, (504, 504)),
        ((1920, 1080), 1000, (672, 378)),  # shrunk to stay under 255,000 pixels
    ],
)
def test_target_size_as_pi_long(size, width, expected):
    w, h = target_size(*size, image_width=width)
    assert (w, h) == expected
    assert w % 14 == 0 and h % 14 == 0 and w * h <= 255_000


def test_frames_load_resized_and_mixed_sizes_are_refused(tmp_path):
    paths = []
    for i, size in enumerate([(96, 54), (96, 54), (80, 54)]):
        paths.append(tmp_path / f"f{i}.png")
        Image.new("RGB", size, (10 * i, 20, 30)).save(paths[-1])
    assert frame_size(paths[:2]) == (96, 54)
    frames = load_frames(paths[:2], target_size(96, 54, image_width=56))
    assert frames.shape == (2, 28, 56, 3) and frames.dtype == np.uint8
    assert (frames[1, ..., 0] == 10).all()
    with pytest.raises(InputError, match="f2.png: frame is 80x54 pixels, the first frame is 96x54"):
        frame_size(paths)
    (tmp_path / "broken.png").write_bytes(b"not an image")
    with pytest.raises(InputError, match="broken.png: cannot read frame"):
        frame_size([paths[0], tmp_path / "broken.png"])


# --- weights ---


def save_tiny_checkpoint(path, model: Pi3, drop: str | None = None):
    save_file({k: v.contiguous() for k, v in model.state_dict().items() if k != drop}, str(path))
    return path


def test_checkpoint_loads_strictly_and_reproduces_the_model(tmp_path):
    model = tiny_model(seed=3)
    path = save_tiny_checkpoint(tmp_path / "model.safetensors", model)
    assert weights.verify_weights_file(path, TINY) == sum(
        p.numel() for p in model.state_dict().values()
    )
    loaded = weights.load_pi3(path, "cpu", TINY)
    images = torch.rand(1, 2, 3, 28, 28)
    with torch.no_grad():
        assert torch.equal(loaded(images).points, model(images).points)


@pytest.mark.parametrize(
    ("kind", "message"),
    [
        ("missing", "not a Pi3 checkpoint: 1 missing keys"),
        ("shape", "camera_head.fc_t.bias: shape \\[4\\], expected \\[3\\]"),
        ("header", "not a readable safetensors file"),
        ("truncated", "not a readable safetensors file .*not fully covered"),
        ("pickle", "must be a .safetensors file"),
        ("absent", "Pi3 weights not found; run `forestfuel weights download pi3`"),
    ],
)
def test_bad_checkpoints_are_refused_with_the_reason(tmp_path, kind, message):
    model = tiny_model()
    path = tmp_path / "model.safetensors"
    if kind == "missing":
        save_tiny_checkpoint(path, model, drop="encoder.norm.bias")
    elif kind == "shape":
        model.camera_head.fc_t.bias = torch.nn.Parameter(torch.zeros(4))
        save_tiny_checkpoint(path, model)
    elif kind == "header":
        save_tiny_checkpoint(path, model)
        path.write_bytes(path.read_bytes()[:100])
    elif kind == "truncated":
        save_tiny_checkpoint(path, model)
        path.write_bytes(path.read_bytes()[:-64])
    elif kind == "pickle":
        path = tmp_path / "model.pth"
        torch.save(model.state_dict(), path)
    with pytest.raises(InputError, match=message):
        weights.verify_weights_file(path, TINY)


def test_missing_weights_say_how_to_get_them(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "empty-cache"))
    monkeypatch.setattr("huggingface_hub.try_to_load_from_cache", lambda *a, **k: None)
    with pytest.raises(InputError) as error:
        weights.resolve_weights_path("")
    text = str(error.value)
    assert "forestfuel weights download pi3" in text and "mvs backend" in text
    assert "CC BY-NC 4.0" in text
    with pytest.raises(InputError, match="reconstruction.weights: Pi3 weights not found"):
        weights.resolve_weights_path(str(tmp_path / "nowhere.safetensors"))
    assert not weights.weights_available("")
    configured = save_tiny_checkpoint(tmp_path / "mine.safetensors", tiny_model())
    assert weights.resolve_weights_path(str(configured)) == configured
    assert weights.weights_available(str(configured))


def test_weights_download_command_states_the_licence_and_checks_the_file(
    tmp_path, monkeypatch, capsys
):
    cached = save_tiny_checkpoint(tmp_path / "model.safetensors", tiny_model())
    calls = []

    def fake_download(repo_id, filename, **kwargs):
        calls.append((repo_id, filename))
        return str(cached)

    monkeypatch.setattr("huggingface_hub.hf_hub_download", fake_download)
    real_verify = weights.verify_weights_file
    monkeypatch.setattr(
        weights, "verify_weights_file", lambda path, config=None: real_verify(path, TINY)
    )
    assert main(["--progress", "jsonl", "weights", "download", "pi3"]) == 0
    out, err = capsys.readouterr()
    assert calls == [("yyfz233/Pi3", "model.safetensors")]
    assert "CC BY-NC 4.0" in err and err.index("CC BY-NC") < err.index("downloading")
    assert out.strip() == str(cached)

    assert main(["weights", "check", str(cached)]) == 0
    assert "a Pi3 checkpoint" in capsys.readouterr().out
    cached.write_bytes(cached.read_bytes()[:50])
    assert main(["weights", "download", "pi3"]) == 2
    assert "not a readable safetensors file" in capsys.readouterr().err
