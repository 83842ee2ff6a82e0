from __future__ import annotations

import json

from forestfuel_core.cli import main


def test_info_reports_backend_and_versions(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path))  # an empty cache: no Pi3 weights
    assert main(["info", "--json"]) == 0
    facts = json.loads(capsys.readouterr().out)
    assert facts["default_backend"] == "mvs" and facts["pi3_weights"] is None
    assert "forestfuel weights download pi3" in facts["pi3_weights_note"]
    assert facts["libraries"]["rasterio"] and facts["proj"]


def test_info_finds_configured_weights(capsys, tmp_path):
    weights = tmp_path / "model.safetensors"
    weights.write_bytes(b"x")
    config = tmp_path / "c.toml"
    config.write_text(f'[reconstruction.pilong]\nweights = "{weights}"\n')
    assert main(["info", "--config", str(config)]) == 0
    out = capsys.readouterr().out
    assert str(weights) in out and "'auto': pilong" in out
