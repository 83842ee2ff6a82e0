"""`forestfuel info`: what this installation can do (versions, reconstruction backends)."""

from __future__ import annotations

import argparse
import importlib.metadata
import json
import platform
import sys

import pyproj
import rasterio

from forestfuel_core import __version__
from forestfuel_core.cli.options import add_config_options, config_from_args
from forestfuel_core.errors import InputError
from forestfuel_core.optional import require

LIBRARIES = (
    "numpy",
    "scipy",
    "rasterio",
    "pyproj",
    "shapely",
    "geopandas",
    "pyogrio",
    "scikit-image",
    "laspy",
    "open3d-cpu",
    "torch",
    "safetensors",
)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "info", help="show versions and available backends", description=__doc__
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    add_config_options(parser)
    parser.set_defaults(func=run)


def installation_facts(weights: str = "") -> dict:
    """Versions of the engine and its libraries, GDAL/PROJ, torch device and Pi3 weights."""
    torch = require("torch", "report the torch device")
    # weights.py imports torch: only after require() has said what is missing
    from forestfuel_core.reconstruction.pi3.weights import resolve_weights_path

    versions = {}
    for name in LIBRARIES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    try:
        weights_path, weights_note = str(resolve_weights_path(weights)), "found"
    except InputError as exc:
        weights_path, weights_note = None, str(exc)
    return {
        "forestfuel": __version__,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "executable": sys.executable,
        "gdal": rasterio.__gdal_version__,
        "proj": pyproj.proj_version_str,
        "libraries": versions,
        "torch_device": "cuda" if torch.cuda.is_available() else "cpu",
        "pi3_weights": weights_path,
        "pi3_weights_note": weights_note,
        "default_backend": "pilong" if weights_path else "mvs",
    }


def run(args: argparse.Namespace, progress) -> int:
    facts = installation_facts(config_from_args(args).reconstruction.methods["pilong"].weights)
    if args.json:
        print(json.dumps(facts, indent=2))
        return 0
    print(f"forestfuel {facts['forestfuel']} (Python {facts['python']}, {facts['platform']})")
    print(f"  GDAL {facts['gdal']}, PROJ {facts['proj']}")
    for name, version in facts["libraries"].items():
        print(f"  {name:<13} {version or 'not installed'}")
    print(f"  torch device  {facts['torch_device']}")
    print(f"  Pi3 weights   {facts['pi3_weights'] or facts['pi3_weights_note']}")
    print(f"  reconstruction backend with 'auto': {facts['default_backend']}")
    return 0
