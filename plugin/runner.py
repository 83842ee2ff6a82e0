"""Running the engine as a child process: progress in, cancel out, errors as messages.

`run_engine` talks to anything shaped like a `QgsProcessingFeedback` (setProgress,
setProgressText, pushInfo, pushWarning, pushConsoleInfo, pushCommandInfo, isCanceled), so it
is tested with a plain fake. No QGIS imports.
"""

from __future__ import annotations

import json
import queue
import shlex
import shutil
import signal
import subprocess
import sys
import threading
from collections import deque
from typing import Any, Protocol

from .engine import (
    INSTALL_HINT,
    EngineError,
    EngineNotFoundError,
    engine_environment,
    engine_message,
    subprocess_flags,
)

POLL_S = 0.1
"""How often the cancel button is looked at while the engine runs."""
CANCEL_GRACE_S = 5.0
"""How long the engine gets to clean up after an interrupt before it is killed."""


class Feedback(Protocol):
    def setProgress(self, progress: float) -> None: ...
    def setProgressText(self, text: str) -> None: ...
    def pushInfo(self, info: str) -> None: ...
    def pushWarning(self, warning: str) -> None: ...
    def pushConsoleInfo(self, info: str) -> None: ...
    def pushCommandInfo(self, info: str) -> None: ...
    def isCanceled(self) -> bool: ...


class EngineCanceledError(EngineError):
    """The user canceled; the engine was stopped."""


class StageProgress:
    """Turns per-stage fractions into one percentage over `expected_stages` stages.

    The engine restarts its fraction at 0 for every stage; the bar never moves backwards.
    """

    def __init__(self, expected_stages: int = 1):
        self.expected_stages = max(1, expected_stages)
        self.stage: str | None = None
        self.stages_done = 0
        self.percent = 0.0

    def update(self, stage: str, fraction: float) -> tuple[float, bool]:
        """The overall percentage and whether `stage` is a new one."""
        new_stage = stage != self.stage
        if new_stage:
            if self.stage is not None:
                self.stages_done += 1
            self.stage = stage
        total = max(self.expected_stages, self.stages_done + 1)
        fraction = min(max(fraction, 0.0), 1.0)
        self.percent = max(self.percent, 100.0 * (self.stages_done + fraction) / total)
        return self.percent, new_stage


def run_engine(
    command: list[str],
    arguments: list[str],
    feedback: Feedback,
    progress: StageProgress | None = None,
) -> list[str]:
    """Run `command --progress jsonl arguments...` and return what it printed on stdout.

    Progress lines on stderr go to `feedback` (through `progress`, which may span several
    runs); when `feedback.isCanceled()` turns true the engine is interrupted (it removes its
    staged outputs) and killed after a grace period. Raises `EngineCanceledError` on cancel
    and `EngineError` with the engine's message on failure.
    """
    if shutil.which(command[0]) is None:
        raise EngineNotFoundError(
            f"The ForestFuel engine {command[0]} does not exist or cannot be run. " + INSTALL_HINT
        )
    argv = [*command, "--progress", "jsonl", *arguments]
    feedback.pushCommandInfo(shlex.join(argv))
    try:
        child = subprocess.Popen(
            _stopped_with_parent(argv),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            encoding="utf-8",
            errors="replace",
            env=engine_environment(),
            bufsize=1,
            creationflags=subprocess_flags(),
        )
    except OSError as exc:
        raise EngineNotFoundError(
            f"Cannot run the ForestFuel engine {command[0]}: {exc}. " + INSTALL_HINT
        ) from exc

    lines: queue.Queue[tuple[str, str | None]] = queue.Queue()
    readers = [
        threading.Thread(target=_read_lines, args=(name, stream, lines), daemon=True)
        for name, stream in (("stdout", child.stdout), ("stderr", child.stderr))
    ]
    for reader in readers:
        reader.start()

    progress = progress or StageProgress()
    stdout: list[str] = []
    stderr_tail: deque[str] = deque(maxlen=50)
    open_streams = 2
    canceled = False
    while open_streams:
        if not canceled and feedback.isCanceled():
            canceled = True
            _stop(child)
        try:
            name, line = lines.get(timeout=POLL_S)
        except queue.Empty:
            if canceled and child.poll() is not None:
                break  # a process the engine started may still hold its pipes open
            continue
        if line is None:
            open_streams -= 1
        elif name == "stdout":
            stdout.append(line.rstrip("\n"))
            feedback.pushInfo(line.rstrip("\n"))
        else:
            _relay(line.rstrip("\n"), feedback, progress, stderr_tail)
    returncode = child.wait()
    if canceled or feedback.isCanceled():
        raise EngineCanceledError(
            "Canceled: the ForestFuel engine was stopped and no output was written."
        )
    if returncode != 0:
        raise EngineError(engine_message(list(stderr_tail), returncode))
    return stdout


def _stopped_with_parent(argv: list[str]) -> list[str]:
    """On Linux the engine is started through util-linux's setpriv so that it is
    interrupted (and removes its staged files) if QGIS dies while it runs."""
    setpriv = shutil.which("setpriv") if sys.platform.startswith("linux") else None
    return [setpriv, "--pdeathsig", "INT", *argv] if setpriv else argv


def _read_lines(name: str, stream, lines: queue.Queue) -> None:
    for line in stream:
        lines.put((name, line))
    stream.close()
    lines.put((name, None))


def _relay(line: str, feedback: Feedback, progress: StageProgress, tail: deque[str]) -> None:
    """One stderr line: a JSON progress record, a message with its level, or plain text."""
    record = _json_record(line)
    if record is None:
        if line.strip():
            tail.append(line)
            if not line.startswith("forestfuel: error:"):  # raised as the exception instead
                feedback.pushConsoleInfo(line)
        return
    message = str(record.get("message", ""))
    stage = str(record.get("stage", ""))
    level = record.get("level")
    if level is not None:
        if level in ("warning", "error"):
            feedback.pushWarning(message)
        else:
            feedback.pushInfo(message)
        return
    fraction = record.get("fraction")
    if not isinstance(fraction, int | float):
        return
    percent, new_stage = progress.update(stage, float(fraction))
    if new_stage:
        feedback.pushInfo(f"[{stage}] {message}" if message else f"[{stage}]")
    feedback.setProgressText(f"{stage}: {message}" if message else stage)
    feedback.setProgress(percent)


def _json_record(line: str) -> dict[str, Any] | None:
    if not line.startswith("{"):
        return None
    try:
        record = json.loads(line)
    except ValueError:
        return None
    return record if isinstance(record, dict) else None


def _stop(child: subprocess.Popen) -> None:
    """Interrupt the engine so it removes its staged files, then kill it if it lingers."""
    if child.poll() is not None:
        return
    if sys.platform == "win32":
        child.terminate()
    else:
        child.send_signal(signal.SIGINT)
    try:
        child.wait(timeout=CANCEL_GRACE_S)
    except subprocess.TimeoutExpired:
        child.kill()
