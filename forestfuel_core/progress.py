"""Progress reporting for the pipeline and the CLI.

Stages below the pipeline only call a plain `ProgressCallback(fraction, message)`; the pipeline
wraps it in a `Progress` that knows the stage name and prints either a bar for people or one
JSON object a line for programs (the QGIS plugin reads those). Messages that are not fractions
(results, warnings) go through `logging` (loggers under "forestfuel_core"); the CLI routes them
to its `Progress` with `log_to`, which writes them with their level.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TextIO

ProgressCallback = Callable[[float, str], None]
"""Called by a stage with the fraction of its work done (0..1) and a short message."""


def no_progress(fraction: float, message: str = "") -> None:
    """A `ProgressCallback` that ignores everything."""


class Progress:
    """Reports stage starts and fractions. The base class is silent."""

    def __init__(self, stream: TextIO | None = None):
        self.stream = stream if stream is not None else sys.stderr
        self.stage_name = ""

    def start(self, stage: str, message: str = "") -> ProgressCallback:
        """Begin a stage and return the callback that its code should call."""
        self.stage_name = stage
        self.report(0.0, message)
        return self.report

    def report(self, fraction: float, message: str = "") -> None:
        """Report progress inside the current stage."""

    def message(self, level: str, text: str) -> None:
        """A message for the user that is not a fraction: a result ("info"), a "warning"."""
        self.stream.write(f"{text}\n" if level == "info" else f"{level}: {text}\n")
        self.stream.flush()

    def close(self) -> None:
        """Finish output (end the bar line)."""


class JsonlProgress(Progress):
    """One JSON object a line: {"stage", "fraction", "message"}; info lines have "level"."""

    def report(self, fraction: float, message: str = "") -> None:
        record = {
            "stage": self.stage_name,
            "fraction": round(float(fraction), 4),
            "message": message,
        }
        self.stream.write(json.dumps(record) + "\n")
        self.stream.flush()

    def message(self, level: str, text: str) -> None:
        record = {"stage": self.stage_name, "level": level, "message": text}
        self.stream.write(json.dumps(record) + "\n")
        self.stream.flush()


class BarProgress(Progress):
    """A one-line text bar per stage, redrawn at most ten times a second. On a stream that
    is not a terminal (a log file, a batch job) the bar is written as a plain line at each
    tenth of a stage instead, so that logs hold no carriage-return redraws."""

    width = 30

    def __init__(self, stream: TextIO | None = None):
        super().__init__(stream)
        self._last_draw = 0.0
        self._open_line = False
        self._last_tenth = -1
        self._terminal = bool(getattr(self.stream, "isatty", lambda: False)())

    def start(self, stage: str, message: str = "") -> ProgressCallback:
        self._end_line()
        self._stage_started = time.monotonic()
        self._last_tenth = -1
        return super().start(stage, message)

    def report(self, fraction: float, message: str = "") -> None:
        now = time.monotonic()
        fraction = min(max(float(fraction), 0.0), 1.0)
        if self._terminal:
            if 0.0 < fraction < 1.0 and now - self._last_draw < 0.1:
                return
        else:
            tenth = int(fraction * 10)
            if tenth == self._last_tenth:
                return
            self._last_tenth = tenth
        self._last_draw = now
        filled = int(round(fraction * self.width))
        bar = "#" * filled + "-" * (self.width - filled)
        elapsed = now - getattr(self, "_stage_started", now)
        line = f"{self.stage_name:<14} [{bar}] {fraction:4.0%} {elapsed:6.1f}s {message}"
        if self._terminal:
            self.stream.write("\r" + line[:119].ljust(119))
            self._open_line = True
        else:
            self.stream.write(line.rstrip() + "\n")
        self.stream.flush()

    def message(self, level: str, text: str) -> None:
        self._end_line()
        super().message(level, text)

    def close(self) -> None:
        self._end_line()

    def _end_line(self) -> None:
        if self._open_line:
            self.stream.write("\n")
            self._open_line = False


def make_progress(kind: str) -> Progress:
    """`kind` is "bar", "jsonl" or "none" (the CLI's --progress)."""
    return {"bar": BarProgress, "jsonl": JsonlProgress, "none": Progress}[kind]()


class _ProgressHandler(logging.Handler):
    """Hands log records to a `Progress`, which writes them with their level."""

    def __init__(self, progress: Progress):
        super().__init__(logging.INFO)
        self.progress = progress

    def emit(self, record: logging.LogRecord) -> None:
        self.progress.message(record.levelname.lower(), record.getMessage())


@contextmanager
def log_to(progress: Progress, logger_name: str = "forestfuel_core") -> Iterator[None]:
    """While the block runs, the engine's log records (INFO and above) go to `progress`
    instead of Python's default handler."""
    logger = logging.getLogger(logger_name)
    handler = _ProgressHandler(progress)
    level, propagate = logger.level, logger.propagate
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    logger.propagate = False
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
        logger.propagate = propagate
