"""Numerical parity of the clean-room Pi3 with the official model (tests/data/pi3/).

The fixture holds the official model's outputs and intermediates under synthetic weights made
by a documented rule (PROVENANCE.md). Here the same weights are generated straight into our
model's parameters, checked against the per-key checksums, and our fp32 CPU forward pass must
meet the fixture's tolerances stage by stage.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from forestfuel_core.reconstruction.pi3.model import Pi3
from forestfuel_core.reconstruction.pi3.weights import synthetic_pi3

PI3_DATA = Path(__file__).parent / "data" / "pi3"


def read_tsv(name: str) -> list[list[str]]:
    return [line.split("\t") for line in (PI3_DATA / name).read_text().splitlines() if line]


def test_state_dict_matches_official_keys_and_shapes():
    official = {key: json.loads(shape) for key, shape, _ in read_tsv("key_shapes.tsv")}
    with torch.device("meta"):
        ours = {key: list(t.shape) for key, t in Pi3().state_dict().items()}
    assert len(official) == 1210
    assert ours == official


def fixture_input() -> torch.Tensor:
    """The fixture's input rule: (1, 3, 3, 224, 308), computed in float64, cast to float32."""
    n, c, y, x = torch.meshgrid(
        torch.arange(3), torch.arange(3), torch.arange(224), torch.arange(308), indexing="ij"
    )
    n, c, y, x = (t.double() for t in (n, c, y, x))
    img = 0.5 + 0.4 * torch.sin(0.05 * (x + 1) * (c + 1) + 0.07 * (y + 1) + 1.3 * n)
    return img.float().unsqueeze(0)


def checksum_mismatches(key: str, tensor: torch.Tensor, expected: list[str]) -> list[str]:
    flat = tensor.reshape(-1)
    total, abs_total = (float(v) for v in expected[:2])
    first3 = [float(v) for v in expected[2].split(",")]
    last = float(expected[3])
    problems = []
    if abs(flat.double().sum().item() - total) > 1e-6 * max(1.0, abs_total):
        problems.append(f"{key}: sum")
    if abs(flat.double().abs().sum().item() - abs_total) > 1e-7 * max(1.0, abs_total):
        problems.append(f"{key}: abs sum")
    if not np.allclose(
        flat[:3].tolist() + [flat[-1].item()], first3 + [last], rtol=1e-7, atol=1e-9
    ):
        problems.append(f"{key}: values")
    return problems


@pytest.fixture(scope="module")
def parity_run():
    """Our fp32 CPU forward under the synthetic weights, with the fixture's intermediates."""
    expected = {row[0]: row[1:] for row in read_tsv("weight_checksums.tsv")[1:]}
    mismatches: list[str] = []
    seen: list[str] = []

    def check(key: str, tensor: torch.Tensor) -> None:
        seen.append(key)
        mismatches.extend(checksum_mismatches(key, tensor, expected[key]))

    model = synthetic_pi3(on_tensor=check)
    reference = np.load(PI3_DATA / "pi3_parity.npz")
    tokens = reference["sample_token_idx"]
    captured: dict[str, list[np.ndarray]] = {}

    def sample(out: torch.Tensor, step: int) -> np.ndarray:
        return out.reshape(3, 357, -1)[:, tokens, ::step].numpy()

    def hook(name, step=None, shape=(3, 357, -1)):
        """A forward hook that stores a copy (or the fixture's sample) of a module's output."""

        def record(_module, _inputs, out):
            if step is not None:
                value = sample(out, step)
            else:
                value = (out if shape is None else out.reshape(shape)).numpy().copy()
            captured.setdefault(name, []).append(value)

        return record

    handles = [
        b.register_forward_hook(hook("encoder_block_samples", 64)) for b in model.encoder.blocks
    ]
    handles += [b.register_forward_hook(hook("decoder_block_samples", 64)) for b in model.decoder]
    handles += [model.decoder[i].register_forward_hook(hook("decoder_hidden")) for i in (-2, -1)]
    handles += [
        model.encoder.register_forward_hook(hook("encoder_tokens", shape=(3, 352, -1))),
        model.point_decoder.register_forward_hook(hook("point_decoder_out_samples", 64)),
        model.conf_decoder.register_forward_hook(hook("conf_decoder_out_samples", 64)),
        model.camera_decoder.register_forward_hook(hook("camera_decoder_out_samples", 64)),
        model.camera_head.more_mlps.register_forward_hook(hook("camera_head_feat", shape=None)),
        model.camera_head.fc_t.register_forward_hook(hook("camera_head_t_raw", shape=None)),
        model.camera_head.fc_rot.register_forward_hook(hook("camera_head_rot_raw", shape=None)),
    ]
    images = fixture_input()
    assert images.double().sum().item() == pytest.approx(float(reference["input_sum"]), rel=1e-12)
    with torch.no_grad():
        output = model(images)
        pos_embed = model.encoder.interpolated_pos_embed(16, 22)
    for handle in handles:
        handle.remove()

    ours = {name: (np.stack(v) if len(v) > 1 else v[0]) for name, v in captured.items()}
    for name in (
        "point_decoder_out_samples",
        "conf_decoder_out_samples",
        "camera_decoder_out_samples",
        "encoder_tokens",
        "camera_head_feat",
        "camera_head_t_raw",
        "camera_head_rot_raw",
    ):
        ours[name] = captured[name][0]
    ours["decoder_hidden"] = np.concatenate(captured["decoder_hidden"], axis=-1)
    ours["pos_embed_interp"] = pos_embed.numpy()
    ours["points"] = output.points.numpy()
    ours["local_points"] = output.local_points.numpy()
    ours["conf"] = output.conf_logits.numpy()
    ours["camera_poses"] = output.camera_poses.numpy()
    return {"ours": ours, "reference": reference, "mismatches": mismatches, "seen": seen}


def rel_l2(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.mark.slow
def test_synthetic_weights_match_the_fixture_checksums(parity_run):
    assert len(parity_run["seen"]) == 1210
    assert parity_run["mismatches"] == []


FP32_ARRAYS = [
    "points",
    "local_points",
    "conf",
    "camera_poses",
    "encoder_tokens",
    "encoder_block_samples",
    "decoder_block_samples",
    "point_decoder_out_samples",
    "conf_decoder_out_samples",
    "camera_decoder_out_samples",
    "camera_head_feat",
    "camera_head_t_raw",
    "camera_head_rot_raw",
]


@pytest.mark.slow
@pytest.mark.parametrize("name", FP32_ARRAYS)
def test_fp32_outputs_match_the_official_model(parity_run, name):
    ours, ref = parity_run["ours"][name], parity_run["reference"][name]
    assert ours.shape == ref.shape
    assert np.isfinite(ours).all()
    rel, max_abs = rel_l2(ours, ref), float(np.abs(ours - ref).max())
    budget = float((np.abs(ours - ref) / (1e-4 + 1e-4 * np.abs(ref))).max())
    print(f"{name}: rel_L2 {rel:.2e}, max |diff| {max_abs:.2e}, allclose budget {budget:.0%}")
    assert rel <= 1e-5
    np.testing.assert_allclose(ours, ref, rtol=1e-4, atol=1e-4)


@pytest.mark.slow
def test_decoder_hidden_matches_within_float16_storage(parity_run):
    ours, ref = parity_run["ours"]["decoder_hidden"], parity_run["reference"]["decoder_hidden"]
    assert ours.shape == ref.shape
    assert rel_l2(ours, ref) <= 1e-3
    np.testing.assert_allclose(ours, ref.astype(np.float32), rtol=2e-3, atol=2e-3)


@pytest.mark.slow
def test_positional_embedding_resize_matches(parity_run):
    ours, ref = parity_run["ours"]["pos_embed_interp"], parity_run["reference"]["pos_embed_interp"]
    assert rel_l2(ours, ref) <= 1e-5
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-6)
