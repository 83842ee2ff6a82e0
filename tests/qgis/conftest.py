"""Tests that run inside real QGIS 3.22 (pytest-qgis in this process, qgis_process.bin in a
child). Without QGIS they are skipped with how to install it, except in CI or as root, where
`bash scripts/setup.sh --qgis` installs it: there a missing QGIS fails the run.
"""

from __future__ import annotations

import os
import shutil
import sys
import textwrap
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
QGIS_PROCESS = Path("/usr/bin/qgis_process.bin")
"""/usr/bin/qgis_process on Debian's 3.22 passes --noversioncheck, which this build rejects."""
INSTALL_QGIS = "install it with `sudo bash scripts/setup.sh --qgis` (Debian: qgis, python3-qgis)"


def qgis_required() -> bool:
    """CI and root runs can install QGIS, so they never skip its tests."""
    in_ci = os.environ.get("CI", "").lower() in ("1", "true", "yes")
    return in_ci or (hasattr(os, "geteuid") and os.geteuid() == 0)


def missing(what: str) -> None:
    """Skip (a developer's machine) or fail (CI, root) because `what` is not installed."""
    if qgis_required():
        pytest.fail(f"{what}; CI and root runs must not skip the QGIS tests: {INSTALL_QGIS}",
                    pytrace=False)
    pytest.skip(f"{what}: {INSTALL_QGIS}")


try:
    import qgis.core  # noqa: F401
except ImportError:
    if qgis_required():
        pytest.fail(f"QGIS is not importable; CI and root runs must not skip the QGIS tests: "
                    f"{INSTALL_QGIS}", pytrace=False)
    pytest.skip(f"QGIS is not importable: {INSTALL_QGIS}", allow_module_level=True)


def pytest_collection_modifyitems(config, items):
    here = Path(__file__).parent
    for item in items:
        if here in Path(item.fspath).parents:
            item.add_marker(pytest.mark.qgis)


@pytest.fixture(scope="session")
def engine_executable(tmp_path_factory) -> Path:
    """A `forestfuel` executable that runs this checkout's engine with this interpreter.

    (The shared virtualenv's own `forestfuel` may point at another checkout.)
    """
    path = tmp_path_factory.mktemp("engine") / "forestfuel"
    path.write_text(textwrap.dedent(f"""\
        #!{sys.executable}
        import sys
        sys.path.insert(0, {str(REPO_ROOT)!r})
        from forestfuel_core.cli import main
        sys.exit(main())
        """), encoding="utf-8")
    path.chmod(0o755)
    return path


@pytest.fixture(scope="session")
def qgis_process() -> Path:
    if not QGIS_PROCESS.exists() and not shutil.which("qgis_process.bin"):
        missing("qgis_process.bin is not installed")
    return QGIS_PROCESS if QGIS_PROCESS.exists() else Path(shutil.which("qgis_process.bin"))
