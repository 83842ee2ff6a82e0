"""The floors of the engine (docs/architecture.md): a stage imports only the floors below it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_stages_import_only_lower_floors():
    # the contract lives in pyproject.toml [tool.importlinter]
    lint = Path(sys.executable).with_name("lint-imports")
    result = subprocess.run(
        [str(lint), "--no-cache"], cwd=ROOT, capture_output=True, text=True, check=False
    )
    assert result.returncode == 0, result.stdout[-3000:]


def test_public_api_names_resolve_and_match_the_typing_imports():
    import ast

    import forestfuel_core as ff

    tree = ast.parse((ROOT / "forestfuel_core" / "__init__.py").read_text(encoding="utf-8"))
    typed = {
        f"{node.module.removeprefix('forestfuel_core.')}:{alias.name}"
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom)
        and node.module
        and node.module.startswith("forestfuel_core.")
        for alias in node.names
    }
    assert typed == {f"{module}:{name}" for name, module in ff._API.items()}
    for name in ff.__all__:
        assert getattr(ff, name) is not None, name
    assert ff.run_cloud.__doc__ and ff.RunResult.__doc__ and ff.locate_treetops.__doc__
    assert "tile_size_m\n        Side of a chunk" in ff.run_tiles.__doc__  # numpydoc, with units
