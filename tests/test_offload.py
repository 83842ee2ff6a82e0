"""The helper process: functions run in a second interpreter, their results, errors and
output, and the inline fallback."""

from __future__ import annotations

import json
import logging
import math
import os
import signal
import threading
import time

import pytest

from forestfuel_core import offload
from forestfuel_core.offload import Offload


def test_functions_run_one_after_another_in_a_second_process():
    with Offload(2) as helper:
        assert helper.children == 1
        child = helper.submit(os.getpid).result()
        assert child != os.getpid()
        assert helper.submit(math.hypot, 3.0, 4.0).result() == 5.0
        assert helper.submit(os.getpid).result() == child  # the same child, started once


@pytest.mark.parametrize("processes", [1, 0])
def test_one_process_runs_every_function_inline(processes):
    with Offload(processes) as helper:
        assert helper.children == 0
        assert helper.submit(os.getpid).result() == os.getpid()
        with pytest.raises(ValueError, match="math domain error"):
            helper.submit(math.sqrt, -1.0).result()


def test_an_interpreter_that_cannot_start_itself_again_runs_inline(monkeypatch):
    """Inside an embedding application sys.executable is the application, not Python."""
    monkeypatch.setattr(offload.sys, "executable", "/usr/bin/qgis")
    with Offload(2) as helper:
        assert helper.children == 0
        assert helper.submit(os.getpid).result() == os.getpid()


def test_an_exception_in_the_child_reaches_the_caller_and_the_child_goes_on():
    with Offload(2) as helper:
        with pytest.raises(ValueError, match="math domain error"):
            helper.submit(math.sqrt, -1.0).result()
        assert helper.submit(math.sqrt, 4.0).result() == 2.0


def test_a_result_that_does_not_pickle_comes_back_as_an_error():
    with Offload(2) as helper:
        with pytest.raises(RuntimeError, match="cannot pickle"):
            helper.submit(threading.Lock).result()
        assert helper.submit(math.sqrt, 9.0).result() == 3.0


def test_what_the_child_prints_does_not_corrupt_its_answers():
    with Offload(2) as helper:
        assert helper.submit(print, "noise on sys.stdout").result() is None
        assert helper.submit(os.system, "echo noise on file descriptor 1").result() == 0
        assert helper.submit(math.hypot, 6.0, 8.0).result() == 10.0


def test_a_child_that_ends_leaves_its_tasks_to_this_process(caplog):
    """Killed for memory, say: the helper only saves time, so the run goes on without it."""
    with Offload(2) as helper:
        assert helper.submit(os.getpid).result() != os.getpid()
        helper._child.kill()
        helper._child.wait()
        with caplog.at_level(logging.WARNING, logger="forestfuel_core.offload"):
            assert helper.submit(os.getpid).result() == os.getpid()
        assert "helper process ended (exit status -9) before getpid was done" in caplog.text
        assert helper.children == 0
        assert helper.submit(math.hypot, 3.0, 4.0).result() == 5.0  # inline from now on


def test_ctrl_c_is_the_callers_to_act_on_not_the_childs(caplog):
    """Ctrl-C reaches the whole process group; the child goes on with its task, and the
    interrupted caller ends it when it leaves the `with`."""
    with Offload(2) as helper:
        child = helper.submit(os.getpid).result()
        os.kill(child, signal.SIGINT)
        time.sleep(0.2)
        assert helper.submit(os.getpid).result() == child
    assert helper._child.returncode == 0 and "helper process ended" not in caplog.text


def test_a_module_the_child_cannot_import_is_a_warning_naming_it(caplog):
    with (
        caplog.at_level(logging.WARNING, logger="forestfuel_core.offload"),
        Offload(2, preload=["no_such_module_of_forestfuel"]) as helper,
    ):
        assert helper.submit(os.getpid).result() == os.getpid()
    assert "No module named 'no_such_module_of_forestfuel'" in caplog.text


def test_the_current_folder_does_not_shadow_the_childs_libraries(tmp_path, monkeypatch):
    (tmp_path / "json.py").write_text("raise SystemExit('the json of the current folder')\n")
    monkeypatch.chdir(tmp_path)
    with Offload(2) as helper:
        assert helper.submit(json.dumps, {"a": 1}).result() == '{"a": 1}'
