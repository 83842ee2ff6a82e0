"""A stand-in for the `forestfuel` command that speaks its process protocol, so the plugin's
runner can be tested for progress, errors and cancel without running a real stage.

    fake_engine.py --progress jsonl ACTION [--out PATH] [ARGS...]

ACTION: `work` (two stages of progress, an info line, one line on stdout, writes
PATH/result.txt with the arguments and the --config file's text), `fail` (an engine error),
`crash` (a traceback), `hang` (writes PATH/partial.txt, then waits; an interrupt removes
PATH and exits 130 as the real engine does), `stubborn` (like hang but ignores interrupts).
Any other action behaves like `work` and also writes, empty, the files that the real
subcommand of that name puts in its --out folder (FILES), so it stands in for it.
"""

from __future__ import annotations

import json
import shutil
import signal
import sys
import time
from pathlib import Path

FILES = {
    "canopy": ("chm.tif", "dsm.tif", "dtm.tif", "density.tif"),
    "segment": ("trees.gpkg", "labels.tif"),
}


def emit(record: dict) -> None:
    sys.stderr.write(json.dumps(record) + "\n")
    sys.stderr.flush()


def option(args: list[str], name: str) -> str | None:
    return args[args.index(name) + 1] if name in args else None


def main(argv: list[str]) -> int:
    assert argv[:2] == ["--progress", "jsonl"], argv
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:  # as the engine's cli.interruptible
        signal.signal(signal.SIGINT, signal.default_int_handler)
    action, args = argv[2], argv[3:]
    out = Path(option(args, "--out") or "")
    if action == "fail":
        emit({"stage": "track", "fraction": 0.0, "message": "reading"})
        print("forestfuel: error: bad.json: cameraFrames: missing", file=sys.stderr)
        return 2
    if action == "crash":
        print(
            "Traceback (most recent call last):\nZeroDivisionError: division by zero",
            file=sys.stderr,
        )
        return 1
    if action in ("hang", "stubborn"):
        if action == "stubborn":
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        out.mkdir(parents=True, exist_ok=True)
        (out / "partial.txt").write_text("half written")
        try:
            emit({"stage": "canopy", "fraction": 0.1, "message": "rasterising"})
            while True:
                time.sleep(0.05)
        except KeyboardInterrupt:
            shutil.rmtree(out, ignore_errors=True)
            print("forestfuel: interrupted", file=sys.stderr)
            return 130
    for stage in ("first", "second"):
        for fraction in (0.0, 0.5, 1.0):
            emit({"stage": stage, "fraction": fraction, "message": f"{stage} {fraction}"})
    emit({"stage": "second", "level": "info", "message": "stand fuel 12.5 t"})
    emit({"stage": "second", "level": "warning", "message": "overlap 65 %"})
    emit({"stage": "second", "level": "info", "message": "warning: is plain text at info"})
    print("plain text on stderr", file=sys.stderr)
    print("result on stdout")
    config = option(args, "--config")
    if not option(args, "--out"):
        return 0
    out.mkdir(parents=True, exist_ok=True)
    for name in FILES.get(action, ()):
        (out / name).write_bytes(b"")
    (out / "result.txt").write_text(
        json.dumps(
            {
                "action": action,
                "args": args,
                "config": Path(config).read_text(encoding="utf-8") if config else None,
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
