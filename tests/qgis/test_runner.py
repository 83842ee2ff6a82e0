"""The engine runner with a fake feedback: progress, messages, errors and cancel."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from plugin import runner
from plugin.engine import EngineError, EngineNotFoundError
from plugin.outputs import STAGING_PREFIX, staging_folder
from plugin.runner import EngineCanceledError, StageProgress, run_engine

REPO_ROOT = Path(__file__).resolve().parents[2]


class FakeFeedback:
    """Records what the runner reports; cancels once `cancel_after` progress updates came."""

    def __init__(self, cancel_after: int | None = None):
        self.cancel_after = cancel_after
        self.progress: list[float] = []
        self.texts: list[str] = []
        self.infos: list[str] = []
        self.warnings: list[str] = []
        self.console: list[str] = []
        self.commands: list[str] = []

    def setProgress(self, progress):
        self.progress.append(progress)

    def setProgressText(self, text):
        self.texts.append(text)

    def pushInfo(self, info):
        self.infos.append(info)

    def pushWarning(self, warning):
        self.warnings.append(warning)

    def pushConsoleInfo(self, info):
        self.console.append(info)

    def pushCommandInfo(self, info):
        self.commands.append(info)

    def isCanceled(self):
        return self.cancel_after is not None and len(self.progress) >= self.cancel_after


def test_progress_and_messages_are_relayed(fake_engine, tmp_path):
    feedback = FakeFeedback()
    stdout = run_engine(
        [str(fake_engine)],
        ["work", "--out", str(tmp_path / "out")],
        feedback,
        StageProgress(expected_stages=2),
    )
    assert stdout == ["result on stdout"]
    assert feedback.progress == sorted(feedback.progress)  # never backwards
    assert feedback.progress[-1] == 100.0  # both stages done
    assert 45.0 <= feedback.progress[len(feedback.progress) // 2] <= 55.0
    assert "[first] first 0.0" in feedback.infos and "[second] second 0.0" in feedback.infos
    assert "stand fuel 12.5 t" in feedback.infos
    assert "warning: is plain text at info" in feedback.infos  # the level decides, not text
    assert feedback.warnings == ["overlap 65 %"]
    assert "second: second 0.5" in feedback.texts
    assert feedback.console == ["plain text on stderr"]
    assert "--progress jsonl work" in feedback.commands[0]
    assert (tmp_path / "out" / "result.txt").exists()


def test_engine_error_message_is_raised(fake_engine):
    with pytest.raises(EngineError) as error:
        run_engine([str(fake_engine)], ["fail"], FakeFeedback())
    assert str(error.value) == "forestfuel: error: bad.json: cameraFrames: missing"


def test_crash_reports_exit_status_and_stderr(fake_engine):
    with pytest.raises(EngineError) as error:
        run_engine([str(fake_engine)], ["crash"], FakeFeedback())
    assert "exit status 1" in str(error.value)
    assert "ZeroDivisionError" in str(error.value)


def test_missing_engine_says_how_to_install(tmp_path):
    with pytest.raises(EngineNotFoundError) as error:
        run_engine([str(tmp_path / "forestfuel")], ["work"], FakeFeedback())
    assert "forestfuel qgis install" in str(error.value)


def test_cancel_interrupts_the_engine_which_cleans_up(fake_engine, tmp_path):
    out = tmp_path / "out"
    started = time.monotonic()
    with pytest.raises(EngineCanceledError):
        run_engine([str(fake_engine)], ["hang", "--out", str(out)], FakeFeedback(cancel_after=1))
    assert time.monotonic() - started < runner.CANCEL_GRACE_S
    assert not out.exists()


def test_cancel_kills_an_engine_that_ignores_the_interrupt(fake_engine, tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "CANCEL_GRACE_S", 0.5)
    started = time.monotonic()
    with pytest.raises(EngineCanceledError):
        run_engine(
            [str(fake_engine)],
            ["stubborn", "--out", str(tmp_path / "out")],
            FakeFeedback(cancel_after=1),
        )
    assert time.monotonic() - started < 10


def test_stage_progress_spreads_stages_and_never_goes_back():
    progress = StageProgress(expected_stages=4)
    assert progress.update("a", 0.5) == (12.5, True)
    assert progress.update("a", 1.0) == (25.0, False)
    assert progress.update("b", 0.0) == (25.0, True)
    assert progress.update("b", 0.2) == (30.0, False)
    # more stages than expected: the total grows and the bar waits instead of going back
    for stage in ("c", "d", "e"):
        progress.update(stage, 0.0)
    assert progress.update("e", 1.0)[0] == 100.0


def test_engine_stops_and_cleans_up_when_qgis_dies(fake_engine, tmp_path):
    """A stand-in for QGIS runs the engine and is killed; the engine is interrupted."""
    if shutil.which("setpriv") is None:
        pytest.skip("util-linux setpriv is not installed")
    out = tmp_path / "out"
    host = subprocess.Popen(
        [
            sys.executable,
            "-c",
            textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(REPO_ROOT)!r})
        from plugin.runner import run_engine
        from test_runner import FakeFeedback
        run_engine([{str(fake_engine)!r}], ["hang", "--out", {str(out)!r}], FakeFeedback())
        """),
        ],
        cwd=Path(__file__).parent,
        env={**os.environ, "PYTHONPATH": str(REPO_ROOT)},
    )
    deadline = time.monotonic() + 60
    while not (out / "partial.txt").exists():
        assert time.monotonic() < deadline and host.poll() is None, "the engine never started"
        time.sleep(0.05)
    host.kill()
    host.wait()
    while out.exists():
        assert time.monotonic() < deadline, "the engine outlived QGIS"
        time.sleep(0.05)


def test_staging_left_by_a_dead_qgis_is_removed(tmp_path):
    finished = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    dead = tmp_path / f"{STAGING_PREFIX}{finished.stdout.strip()}-abc"
    alive = tmp_path / f"{STAGING_PREFIX}{os.getpid()}-def"
    for folder in (dead, alive):
        (folder / "canopy").mkdir(parents=True)
    with staging_folder(tmp_path) as stage:
        assert stage.name.startswith(f"{STAGING_PREFIX}{os.getpid()}-")
        assert not dead.exists() and alive.exists()
    assert not stage.exists()
