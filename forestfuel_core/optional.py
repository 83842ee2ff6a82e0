"""Libraries imported only where they are used (open3d, torch), and what to do when one fails.

A native wheel that cannot load (a Debian library missing, a broken install) raises an
ImportError deep inside the library; `require` turns it into one `MissingLibraryError` line
that names the library, what needs it and the command that installs it. The Debian packages
that provide the shared libraries the wheels link against are listed once, in
data/debian_runtime.txt, which scripts/setup.sh installs.
"""

from __future__ import annotations

import importlib
import re
import sys
from functools import cache
from importlib.resources import files
from types import ModuleType

from forestfuel_core.errors import ForestFuelError

RUNTIME_LIST = "debian_runtime.txt"
"""soname and Debian package, one pair a line, in forestfuel_core/data."""

PIP_REQUIREMENTS = {"open3d": "open3d-cpu", "torch": "torch==2.13.0"}
"""What to pip-install for a module whose distribution is named otherwise, or pinned (torch:
scripts/setup.sh's CPU build; an unpinned torch pulls a multi-GB CUDA build)."""

_CANNOT_OPEN = re.compile(r"([\w.+-]+\.so[\w.]*): cannot open shared object file")


class MissingLibraryError(ForestFuelError):
    """A library that the command needs cannot be imported; the message says how to fix it."""


@cache
def debian_packages() -> dict[str, str]:
    """The Debian package of each shared library in data/debian_runtime.txt, by soname."""
    text = files("forestfuel_core").joinpath("data", RUNTIME_LIST).read_text(encoding="utf-8")
    pairs = (line.split() for line in text.splitlines() if line.strip() and line[0] != "#")
    return {soname: package for soname, package in pairs}


def missing_shared_library(message: str) -> str | None:
    """The shared library that an import error message says could not be loaded, if any."""
    found = _CANNOT_OPEN.search(message)
    return found.group(1) if found else None


def install_command(message: str, pip_requirement: str) -> str:
    """The command that fixes the import error `message` of the pip requirement that provides
    the module."""
    library = missing_shared_library(message)
    if library is None:
        return f"{sys.executable} -m pip install {pip_requirement}"
    package = debian_packages().get(library)
    if package is None:
        return f"apt-file search {library}, then sudo apt-get install the package it names"
    return f"sudo apt-get install {package}"


def require(module: str, purpose: str) -> ModuleType:
    """Import `module`, needed to `purpose`; a failure raises one MissingLibraryError line."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        message = str(exc)
        library = missing_shared_library(message)
        what = f"cannot load {library}" if library else f"cannot be imported ({message})"
        raise MissingLibraryError(
            f"{module} {what}; it is needed to {purpose}. "
            f"Install with: {install_command(message, PIP_REQUIREMENTS.get(module, module))}"
        ) from None
