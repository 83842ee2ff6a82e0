"""The hostile-input corpus (corpus.py) through the CLI: every case is refused with exit 2 and
one line naming the file and the field, without a traceback, without leaving any output and
without touching an input, within a time and memory budget. A sample runs as real
subprocesses (what the QGIS plugin does), and an unexpected exception gives a crash report."""

from __future__ import annotations

import hashlib
import os
import resource
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from forestfuel_core.cli import main
from tests.hostile.corpus import CASES, write_inputs

REPO = Path(__file__).resolve().parents[2]
MEMORY_BUDGET = 3 * 1024**3
"""Address space a case may add to the test process (RLIMIT_AS)."""
SECONDS_BUDGET = 60.0
CASES_BY_NAME = {case.name: case for case in CASES}


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("hostile")
    write_inputs(root / "in")
    (root / "cache").mkdir()
    # matplotlib writes its font cache under XDG_CACHE_HOME when first imported: make it
    # now, so that no case is blamed for it
    subprocess.run(
        [sys.executable, "-c", "import matplotlib.figure"],
        check=True,
        env={**os.environ, "XDG_CACHE_HOME": str(root / "cache")},
    )
    return root


def snapshot(root: Path) -> dict[str, str]:
    """Every path under `root` with its content hash (folders: their mode)."""
    state = {}
    for path in sorted(root.rglob("*")):
        mode = oct(path.lstat().st_mode)
        key = str(path.relative_to(root))
        state[key] = mode if path.is_dir() else mode + hashlib.sha256(path.read_bytes()).hexdigest()
    return state


@contextmanager
def memory_budget(extra_bytes: int):
    """Cap this process's address space at its current size plus `extra_bytes`."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    with open("/proc/self/status", encoding="ascii") as status:
        size = next(int(line.split()[1]) * 1024 for line in status if line.startswith("VmSize"))
    limit = size + extra_bytes if hard == resource.RLIM_INFINITY else min(size + extra_bytes, hard)
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def test_corpus_is_large():
    assert len(CASES) >= 150
    assert len(CASES_BY_NAME) == len(CASES), "case names are unique"
    commands = {
        next(a for a in case.argv if not a.startswith("-") and a != "jsonl") for case in CASES
    }
    from forestfuel_core.cli import COMMANDS

    assert set(COMMANDS) <= commands


@pytest.mark.parametrize("case", CASES, ids=lambda case: case.name)
def test_hostile_input(case, corpus, capsys, monkeypatch):
    inputs, outputs = corpus / "in", corpus / "out"
    monkeypatch.setenv("XDG_CACHE_HOME", str(corpus / "cache"))
    for key, value in case.environment(inputs, outputs).items():
        monkeypatch.setenv(key, value)
    before = snapshot(corpus)
    started = time.perf_counter()
    with memory_budget(MEMORY_BUDGET):
        try:
            code = main(case.arguments(inputs, outputs))
        except SystemExit as exc:  # argparse refuses an option value
            code = exc.code
    seconds = time.perf_counter() - started
    err = capsys.readouterr().err
    assert code == case.exit_code, err
    assert "Traceback" not in err
    errors = [line for line in err.splitlines() if line.startswith("forestfuel: error")]
    assert len(errors) == 1, err
    for name in case.names:
        assert name in errors[0], f"{name!r} not in {errors[0]!r}"
    assert snapshot(corpus) == before, "an input changed or an output was left behind"
    assert seconds < SECONDS_BUDGET


SUBPROCESS_SAMPLE = (
    "plugin_canopy_ten_points_11km",
    "plugin_segment_huge",
    "track_deep",
    "synth_huge_px",
)
"""Cases run as the plugin runs the engine: a child process, here with 4 GiB of address
space (each start costs seconds, so only a sample)."""


def _limit_child_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (4 * 1024**3, resource.RLIM_INFINITY))


@pytest.mark.parametrize("name", SUBPROCESS_SAMPLE)
def test_hostile_input_in_a_subprocess(name, corpus):
    case = CASES_BY_NAME[name]
    inputs, outputs = corpus / "in", corpus / "out"
    env = {
        **os.environ,
        "PYTHONPATH": str(REPO),
        "XDG_CACHE_HOME": str(corpus / "cache"),
        **case.environment(inputs, outputs),
    }
    before = snapshot(corpus)
    done = subprocess.run(
        [sys.executable, "-m", "forestfuel_core", *case.arguments(inputs, outputs)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        preexec_fn=_limit_child_memory,
        check=False,
    )
    assert done.returncode == case.exit_code, done.stderr
    assert "Traceback" not in done.stderr
    assert all(name in done.stderr for name in case.names), done.stderr
    assert snapshot(corpus) == before
    assert resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss < 3 * 1024**2  # KiB


def test_unexpected_exception_gives_a_crash_report(tmp_path):
    """A bug prints one line with the crash report's path and exits 1; the report holds the
    traceback and the versions."""
    script = (
        "import sys; import forestfuel_core.cli.config as command; "
        "command.dump_config = lambda config: 1 / 0; "
        "from forestfuel_core.cli import main; sys.exit(main(['config', '--dump']))"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO), "XDG_CACHE_HOME": str(tmp_path)}
    done = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )
    assert done.returncode == 1
    assert "Traceback" not in done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "ZeroDivisionError" in lines[0], done.stderr
    reports = list((tmp_path / "forestfuel" / "crashes").iterdir())
    assert len(reports) == 1 and str(reports[0]) in lines[0]
    text = reports[0].read_text()
    assert "Traceback" in text and "ZeroDivisionError" in text and "numpy" in text
    assert "config --dump" in text
