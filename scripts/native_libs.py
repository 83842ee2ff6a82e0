"""The system shared libraries that the venv's native wheels link against, and their Debian
packages.

Runs `ldd` over every extension module and bundled library (*.so) of the running
interpreter's site-packages, keeps what resolves outside the venv (the wheels' own .libs
folders are inside it) and maps each file to its Debian package with `dpkg -S`. A new machine
has only what these packages provide if scripts/setup.sh installs them, so
forestfuel_core/data/debian_runtime.txt must list every one (tests/test_native_libs.py checks).

  .venv/bin/python scripts/native_libs.py          soname, package, path; one a line
  .venv/bin/python scripts/native_libs.py --check  also list what debian_runtime.txt lacks
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import sysconfig
from collections.abc import Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

_LDD_LINE = re.compile(r"^\s*(\S+) => (?:(/\S+) \(0x[0-9a-f]+\)|(not found))", re.MULTILINE)

NEVER_LOADED = ("open3d/open3d_tf_ops.so",)
"""Shared objects that the engine never loads: open3d's TensorFlow ops (open3d.ml.tf) need
TensorFlow's own libtensorflow_framework."""


@dataclass(frozen=True)
class SystemLibrary:
    """A shared library from outside the venv: its soname, the file it resolved to (None when
    the loader cannot find it), its Debian package (None when unknown), one module that needs
    it, and `via`: another such library that loads it, whose package therefore depends on this
    one's (apt brings it; None when the list must name it)."""

    soname: str
    path: str | None
    package: str | None
    needed_by: str
    via: str | None = None


def site_packages() -> Path:
    """The running interpreter's own site-packages (not the system's)."""
    return Path(sysconfig.get_paths()["platlib"])


def shared_objects(root: Path) -> list[Path]:
    """Every extension module and bundled library under `root`, in a stable order."""
    return sorted(p for p in root.rglob("*.so*") if p.is_file() and ".so" in p.suffixes)


def ldd(path: Path) -> dict[str, str | None]:
    """soname -> resolved file (None: not found) of everything `path` loads, transitively."""
    result = subprocess.run(["ldd", str(path)], capture_output=True, text=True, check=False)
    return {m[1]: (None if m[3] else m[2]) for m in _LDD_LINE.finditer(result.stdout)}


def _usrmerge_twin(path: str) -> str:
    """The same file under /usr or outside it: dpkg may have recorded either since usrmerge."""
    return path.removeprefix("/usr") if path.startswith("/usr/") else "/usr" + path


def debian_package(path: str) -> str | None:
    """The Debian package that holds `path` (architecture suffix dropped), or None."""
    for candidate in (path, _usrmerge_twin(path), str(Path(path).resolve())):
        result = subprocess.run(
            ["dpkg", "-S", candidate], capture_output=True, text=True, check=False
        )
        if result.returncode == 0 and ":" in result.stdout:
            return result.stdout.split(":")[0].split(",")[0].strip()
    return None


def system_libraries(root: Path | None = None, workers: int = 2) -> list[SystemLibrary]:
    """The libraries from outside `root` (default: this venv's site-packages) that its shared
    objects need, one entry a soname, sorted by soname."""
    root = root or site_packages()
    venv = Path(sys.prefix).resolve()
    objects = [p for p in shared_objects(root) if str(p.relative_to(root)) not in NEVER_LOADED]
    bundled = {p.name for p in objects}
    with ThreadPoolExecutor(workers) as pool:
        resolved = list(pool.map(ldd, objects))
    needed: dict[str, tuple[str | None, str]] = {}
    for module, libraries in zip(objects, resolved, strict=True):
        for soname, path in libraries.items():
            # A bundled library that ldd cannot place is found through a module loaded first
            # (torch's libc10 for open3d's torch ops, a .libs sibling without an rpath).
            inside = (
                Path(path).resolve().is_relative_to(venv) if path is not None else soname in bundled
            )
            if not inside and (soname not in needed or path is None):
                needed[soname] = (path, str(module.relative_to(root)))
    via = loaded_through({s: p for s, (p, _) in needed.items() if p is not None})
    return [
        SystemLibrary(soname, path, debian_package(path) if path else None, module, via.get(soname))
        for soname, (path, module) in sorted(needed.items())
    ]


def loaded_through(paths: dict[str, str]) -> dict[str, str]:
    """For each soname in `paths` (soname -> file) that another of them loads, one that does
    and is itself loaded by none (a library only in a loading cycle stays its own root)."""
    loads = {soname: set(ldd(Path(path))) & set(paths) - {soname} for soname, path in paths.items()}
    roots = [s for s in sorted(paths) if not any(s in deps for deps in loads.values())]
    reached = set(roots).union(*(loads[r] for r in roots))
    roots += sorted(set(paths) - reached)
    return {dep: root for root in roots for dep in sorted(loads[root]) if dep not in roots}


def uncovered(libraries: Iterable[SystemLibrary], listed: dict[str, str]) -> list[str]:
    """One line for each library that is not installed on this machine, or that neither
    `listed` (soname -> package) names nor a listed library loads."""
    problems = []
    for lib in libraries:
        if lib.path is None:
            fix = (
                f"run scripts/setup.sh, it installs {listed[lib.soname]}"
                if lib.soname in listed
                else "and no package is listed for it"
            )
            problems.append(f"{lib.soname}: not found (needed by {lib.needed_by}); {fix}")
        elif lib.package is None:
            problems.append(f"{lib.soname}: {lib.path} belongs to no Debian package")
        elif lib.via is None and listed.get(lib.soname) != lib.package:
            problems.append(
                f"{lib.soname}: package {lib.package} is not listed for it "
                f"(needed by {lib.needed_by})"
            )
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--check",
        action="store_true",
        help="exit 1 if forestfuel_core/data/debian_runtime.txt lacks any",
    )
    args = parser.parse_args(argv)
    libraries = system_libraries()
    for lib in libraries:
        print(f"{lib.soname}\t{lib.package or '?'}\t{lib.path or 'not found'}\t{lib.needed_by}")
    if not args.check:
        return 0
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from forestfuel_core.optional import debian_packages

    problems = uncovered(libraries, debian_packages())
    for line in problems:
        print(f"missing: {line}", file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
