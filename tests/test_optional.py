"""A missing optional library is one line naming it and its install command, never a traceback."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from forestfuel_core.cli import EXIT_USER_ERROR, main
from forestfuel_core.optional import MissingLibraryError, require
from forestfuel_core.synthetic.scene import write_synthetic_export
from tests.ges_scenes import TINY

ROOT = Path(__file__).resolve().parent.parent
NO_LIBUSB = "libusb-1.0.so.0: cannot open shared object file: No such file or directory"


def forestfuel_without_open3d(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    """`forestfuel ARGS` where `import open3d` fails as it does on a machine without libusb."""
    fake = tmp_path / "fake" / "open3d"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text(f"raise ImportError({NO_LIBUSB!r})\n", encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(fake.parent), str(ROOT)])}
    return subprocess.run(
        [sys.executable, "-m", "forestfuel_core", "--progress", "none", *args],
        capture_output=True,
        text=True,
        env=env,
        check=False,
        timeout=300,
    )


@pytest.mark.parametrize("command", ["synth", "demo"])
def test_without_open3d_the_cli_names_the_library_and_the_package(tmp_path, command):
    out = tmp_path / "out"
    args = (
        [str(out)]
        if command == "synth"
        else ["--out", str(out), "--cache", str(tmp_path / "cache")]
    )
    result = forestfuel_without_open3d(tmp_path, command, *args)
    assert result.returncode == EXIT_USER_ERROR, result.stderr
    assert "Traceback" not in result.stderr
    [line] = result.stderr.strip().splitlines()
    assert line.startswith("forestfuel: error: open3d cannot load libusb-1.0.so.0")
    assert line.endswith("sudo apt-get install libusb-1.0-0")
    assert not out.exists()


def test_a_module_that_is_not_installed_gets_its_pip_command(monkeypatch):
    monkeypatch.setitem(sys.modules, "open3d", None)
    with pytest.raises(MissingLibraryError, match="render a scene.*pip install open3d-cpu$"):
        require("open3d", "render a scene")


def test_reconstruct_without_torch_says_so_and_writes_nothing(tmp_path, monkeypatch, capsys):
    track = write_synthetic_export(TINY, tmp_path / "export")
    monkeypatch.setitem(sys.modules, "torch", None)
    out = tmp_path / "recon"
    assert main(["--progress", "none", "reconstruct", str(track), "--out", str(out)]) == 2
    [line] = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("forestfuel: error: torch cannot be imported")
    assert line.endswith("pip install torch==2.13.0")
    assert not out.exists()
