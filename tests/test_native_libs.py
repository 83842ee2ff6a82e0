"""The native wheels load on this machine, and setup.sh installs every system library they need.

A wheel that links against a Debian library missing on a new machine (libusb-1.0 for open3d)
imports wherever that library happens to be installed: each import runs in a fresh
interpreter, and the library list is checked against what `ldd` finds in the wheels.
"""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
from functools import cache
from pathlib import Path

import pytest

from forestfuel_core.optional import debian_packages, install_command, missing_shared_library

ROOT = Path(__file__).resolve().parent.parent

NATIVE_MODULES = {
    "open3d": ["open3d"],
    "rasterio": ["rasterio", "rasterio.features", "rasterio.fill", "rasterio.shutil"],
    "pyogrio": ["pyogrio"],
    "pyproj": ["pyproj"],
    "laspy": ["laspy", "lazrs"],
    "scikit-image": ["skimage.segmentation", "skimage.morphology"],
    "scipy": [
        "scipy.ndimage",
        "scipy.optimize",
        "scipy.sparse.csgraph",
        "scipy.sparse.linalg",
        "scipy.spatial.transform",
    ],
    "torch": ["torch"],
    "shapely": ["shapely"],
    "matplotlib": ["matplotlib.backends.backend_agg"],
    "pillow": ["PIL.Image"],
}
"""The engine's native modules by the distribution that provides them (what the engine imports)."""


@cache
def load_native_libs():
    """scripts/native_libs.py as a module (registered, as its dataclass needs)."""
    spec = importlib.util.spec_from_file_location("native_libs", ROOT / "scripts/native_libs.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("distribution", sorted(NATIVE_MODULES))
def test_native_module_imports_in_a_fresh_interpreter(distribution):
    modules = NATIVE_MODULES[distribution]
    code = "".join(f"import {name}\n" for name in modules)
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=False, timeout=300
    )
    if result.returncode != 0:
        last = result.stderr.strip().splitlines()[-1]
        library = missing_shared_library(last)
        what = f"cannot load {library}" if library else last
        pytest.fail(f"{', '.join(modules)} {what}; fix: {install_command(last, distribution)}")


def test_import_errors_name_the_missing_library_and_its_package():
    message = "libusb-1.0.so.0: cannot open shared object file: No such file or directory"
    assert missing_shared_library(message) == "libusb-1.0.so.0"
    assert install_command(message, "open3d-cpu") == "sudo apt-get install libusb-1.0-0"
    assert missing_shared_library("No module named 'open3d'") is None
    assert install_command("No module named 'open3d'", "open3d-cpu").endswith(
        "pip install open3d-cpu"
    )


def test_setup_installs_every_package_of_the_runtime_list():
    listed = subprocess.run(
        ["bash", str(ROOT / "scripts/setup.sh"), "--apt-packages"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert set(debian_packages().values()) <= set(listed)
    assert "libusb-1.0-0" in listed
    assert "qgis" not in listed


def test_a_library_missing_from_the_list_or_the_machine_is_named():
    native_libs = load_native_libs()
    usb = native_libs.SystemLibrary(
        "libusb-1.0.so.0", "/lib/libusb-1.0.so.0", "libusb-1.0-0", "open3d/libOpen3D.so.0.20"
    )
    assert native_libs.uncovered([usb], {"libusb-1.0.so.0": "libusb-1.0-0"}) == []
    [problem] = native_libs.uncovered([usb], {})
    assert problem.startswith("libusb-1.0.so.0: package libusb-1.0-0 is not listed")
    udev = native_libs.SystemLibrary(
        "libudev.so.1", "/lib/libudev.so.1", "libudev1", "open3d", via="libusb-1.0.so.0"
    )
    assert native_libs.uncovered([udev], {}) == []  # libusb-1.0-0 depends on libudev1
    absent = native_libs.SystemLibrary("libusb-1.0.so.0", None, None, "open3d/libOpen3D.so.0.20")
    [problem] = native_libs.uncovered([absent], {"libusb-1.0.so.0": "libusb-1.0-0"})
    assert "not found" in problem and "libusb-1.0-0" in problem


@pytest.mark.slow
@pytest.mark.skipif(
    shutil.which("dpkg") is None or shutil.which("ldd") is None,
    reason="needs Debian's dpkg and ldd",
)
def test_runtime_list_covers_every_system_library_the_wheels_link_against():
    native_libs = load_native_libs()
    libraries = native_libs.system_libraries()
    assert "libc.so.6" in {lib.soname for lib in libraries}
    problems = native_libs.uncovered(libraries, debian_packages())
    assert not problems, "forestfuel_core/data/debian_runtime.txt:\n" + "\n".join(problems)
