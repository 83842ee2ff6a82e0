"""The progress bar: redrawn in place on a terminal, plain lines in a log."""

from __future__ import annotations

import io

from forestfuel_core.progress import BarProgress


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def run_stage(progress: BarProgress) -> None:
    report = progress.start("rasters", "reading")
    for i in range(1, 1001):
        report(i / 1000, f"{i} points")
    progress.message("info", "done")
    progress.close()


def test_a_log_gets_one_plain_line_per_tenth_of_a_stage():
    log = io.StringIO()
    run_stage(BarProgress(log))
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue()
    assert lines[0].startswith("rasters") and "0%" in lines[0] and lines[0].endswith("reading")
    assert [line.split("]")[1].split()[0] for line in lines[1:-1]] == [
        f"{10 * i}%" for i in range(1, 11)
    ]
    assert lines[-2].endswith("1000 points") and lines[-1] == "done"


def test_a_terminal_gets_the_bar_redrawn_on_one_line():
    terminal = Terminal()
    run_stage(BarProgress(terminal))
    text = terminal.getvalue()
    bar, message, end = text.split("\n")
    redraws = bar.split("\r")[1:]
    assert 2 <= len(redraws) < 1000  # drawn at most ten times a second, and at the end
    assert "[" + "#" * 30 + "] 100%" in redraws[-1] and "1000 points" in redraws[-1]
    assert message == "done" and end == ""


def test_engine_warnings_reach_the_jsonl_stream_with_their_level():
    import json
    import logging

    from forestfuel_core.progress import JsonlProgress, log_to

    stream = io.StringIO()
    progress = JsonlProgress(stream)
    progress.start("rasters")
    with log_to(progress):
        logging.getLogger("forestfuel_core.canopy.chm").warning("%d cells look odd", 3)
        logging.getLogger("forestfuel_core.pipeline").debug("not shown")
    logging.getLogger("forestfuel_core.pipeline").warning("after the block: not in the stream")
    records = [json.loads(line) for line in stream.getvalue().splitlines()]
    assert records[-1] == {"stage": "rasters", "level": "warning", "message": "3 cells look odd"}
    assert len(records) == 2


def test_people_see_warnings_marked_as_such():
    log = io.StringIO()
    BarProgress(log).message("warning", "the cloud declares no CRS")
    assert log.getvalue() == "warning: the cloud declares no CRS\n"
