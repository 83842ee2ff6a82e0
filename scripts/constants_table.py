"""Write the Constants section of docs/method.md from the engine's own parameter list.

    python scripts/constants_table.py          rewrite the section in place
    python scripts/constants_table.py --check  exit 1 if the section is out of date

One table per configuration section: every key (a method's keys as `method.key`), its unit,
its default and, in brackets, the paper preset's value where it differs, and the key's own
description (`forestfuel config --describe`).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from forestfuel_core.config import describe_config, preset  # noqa: E402

METHOD_MD = ROOT / "docs" / "method.md"
HEADING = "\n## Constants\n"
UNITS = {
    "_m": "m",
    "_m2": "m2",
    "_deg": "deg",
    "_px": "px",
    "_s": "s",
    "_kg": "kg",
    "_per_m2": "1/m2",
    "_t": "t",
}
INTRO = (
    "Every key of the configuration with its unit and default; where the paper preset "
    "differs, its value is in brackets. [Presets](#presets) says why. This section is "
    "written by `scripts/constants_table.py` from the engine's own descriptions "
    "(`forestfuel config --describe`).\n"
)


def _unit(key: str) -> str:
    for suffix, unit in sorted(UNITS.items(), key=lambda item: -len(item[0])):
        if key.endswith(suffix):
            return unit
    return "-"


def _value(value) -> str:
    return f"`{json.dumps(value)}`"


def _meaning(doc: str) -> str:
    return " ".join(doc.split()).replace("|", "\\|")


def constants_section() -> str:
    """The Markdown of the section, heading included."""
    default, paper = describe_config(preset("default")), describe_config(preset("paper"))
    parts = [HEADING, "\n", INTRO]
    for section, keys in default.items():
        parts.append(f"\n### {section}\n\n| key | unit | default | meaning |\n|---|---|---|---|\n")
        for key, entry in keys.items():
            value = _value(entry["value"])
            paper_value = paper[section][key]["value"]
            if paper_value != entry["value"]:
                value += f" [{_value(paper_value)}]"
            parts.append(f"| `{key}` | {_unit(key)} | {value} | {_meaning(entry['doc'])} |\n")
    return "".join(parts)


def updated(text: str) -> str:
    """`text` (docs/method.md) with its Constants section (the last one) replaced."""
    return text[: text.index(HEADING)] + constants_section()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check, exit 1 if stale")
    args = parser.parse_args()
    text = METHOD_MD.read_text(encoding="utf-8")
    new = updated(text)
    if args.check:
        return int(new != text)
    METHOD_MD.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
