"""Files of the repository that must agree: links into docs/, the documented parameters, the
version."""

from __future__ import annotations

import importlib.util
import re
import tomllib
import unicodedata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
CITATION = re.compile(r"docs/([\w-]+\.md)#([\w-]+)")
LINK = re.compile(r"\]\(([\w-]+\.md)?#([\w-]+)\)")


def github_anchors(markdown: str) -> set[str]:
    """The anchors GitHub gives the headings of `markdown`: lower case, punctuation dropped,
    spaces as hyphens, a repeated anchor numbered -1, -2, ..."""
    anchors: set[str] = set()
    seen: dict[str, int] = {}
    fenced = False
    for line in markdown.splitlines():
        if line.startswith("```"):
            fenced = not fenced
        match = None if fenced else re.match(r"#{1,6} +(.+?) *#* *$", line)
        if match is None:
            continue
        text = unicodedata.normalize("NFC", match[1]).lower()
        slug = "".join(c for c in text if c.isalnum() or c in " -_").replace(" ", "-")
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        anchors.add(slug if count == 0 else f"{slug}-{count}")
    return anchors


def test_github_anchors_follow_githubs_rule():
    text = "# The `default` preset\n```\n# not a heading\n```\n## Project file (.esp)\n## A\n## A\n"
    assert github_anchors(text) == {"the-default-preset", "project-file-esp", "a", "a-1"}


def test_every_docs_anchor_cited_in_the_code_exists():
    cited = [
        (path, name, anchor)
        for folder in ("forestfuel_core", "plugin", "tests")
        for path in sorted((ROOT / folder).rglob("*.py"))
        for name, anchor in CITATION.findall(path.read_text(encoding="utf-8"))
    ]
    assert cited, "no docstring cites docs/...md#anchor"
    anchors = {
        doc.name: github_anchors(doc.read_text(encoding="utf-8")) for doc in DOCS.glob("*.md")
    }
    missing = [
        f"{path.relative_to(ROOT)}: docs/{name}#{anchor}"
        for path, name, anchor in cited
        if anchor not in anchors.get(name, set())
    ]
    assert not missing


@pytest.mark.parametrize("doc", sorted(p.name for p in DOCS.glob("*.md")))
def test_links_between_the_documents_exist(doc):
    text = (DOCS / doc).read_text(encoding="utf-8")
    missing = [
        f"{target or doc}#{anchor}"
        for target, anchor in LINK.findall(text)
        if anchor not in github_anchors((DOCS / (target or doc)).read_text("utf-8"))
    ]
    assert not missing


def test_method_documents_every_parameter():
    """docs/method.md#constants is what scripts/constants_table.py writes from the engine's
    own parameter list: every key, its default, the paper's value and its description."""
    spec = importlib.util.spec_from_file_location(
        "constants_table", ROOT / "scripts" / "constants_table.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    text = (DOCS / "method.md").read_text(encoding="utf-8")
    assert module.updated(text) == text, "run: python scripts/constants_table.py"


def test_version_stands_in_forestfuel_core_only():
    """pyproject.toml takes it from forestfuel_core.__version__; metadata.txt must equal it
    (qgis_package.read_metadata refuses it otherwise, tests/test_qgis_package.py)."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert "version" not in project["project"]
    assert "version" in project["project"]["dynamic"]
    dynamic = project["tool"]["setuptools"]["dynamic"]["version"]
    assert dynamic == {"attr": "forestfuel_core.__version__"}
