"""Shared fixtures. Test data lives in tests/data (see tests/data/README.md for origins)."""

from __future__ import annotations

from pathlib import Path

import pytest

DATA_DIR = Path(__file__).parent / "data"


@pytest.fixture
def data_dir() -> Path:
    return DATA_DIR


def pytest_unconfigure(config):
    """Leave without QGIS's teardown at interpreter exit, which crashed (SIGSEGV) after every
    test had passed once the method-choice dialogs were tested; the exit status is pytest's."""
    import os
    import sys

    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(config._ff_exitstatus if hasattr(config, "_ff_exitstatus") else 0)


def pytest_sessionfinish(session, exitstatus):
    session.config._ff_exitstatus = int(exitstatus)
