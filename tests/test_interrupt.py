"""A cancelled run leaves nothing behind, even when it was started with SIGINT ignored (as a
shell starts its background jobs): the QGIS plugin cancels the engine with SIGINT."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")


def test_a_run_started_with_sigint_ignored_still_stops_and_cleans_up(tmp_path: Path):
    out = tmp_path / "scene"
    engine = [sys.executable, "-m", "forestfuel_core", "--progress", "jsonl", "synth", str(out)]
    child = subprocess.Popen(  # the shell ignores SIGINT and its exec passes that on
        ["bash", "-c", 'trap "" INT; exec "$@"', "bash", *engine],
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])},
    )
    assert child.stderr is not None
    for line in child.stderr:  # interrupt once the rendering is under way
        if "rendered frame" in line:
            break
    child.send_signal(signal.SIGINT)
    rest = child.stderr.read()
    assert child.wait(timeout=60) == 130, rest
    assert "interrupted" in rest
    assert not out.exists()
