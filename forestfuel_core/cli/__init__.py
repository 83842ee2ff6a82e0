"""The `forestfuel` command line. One module per subcommand, each with `register(subparsers)`.

Errors a user can act on (`ForestFuelError`) print as one line and exit with status 2;
nothing partial is left behind because every writer stages its output (atomic.py). Any other
exception prints one line with the path of a crash report (crash.py) and exits with 1.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
from collections.abc import Sequence

from forestfuel_core import __version__
from forestfuel_core.cli.crash import one_line, write_crash_report
from forestfuel_core.errors import ForestFuelError
from forestfuel_core.progress import log_to, make_progress

COMMANDS = (
    "demo",
    "run",
    "catalog",
    "plan",
    "esp",
    "track",
    "synth",
    "reconstruct",
    "align",
    "canopy",
    "segment",
    "fuel",
    "evaluate",
    "config",
    "weights",
    "qgis",
    "info",
)
"""Subcommand modules of this package, in the order `--help` lists them."""

EXIT_CRASH = 1
EXIT_USER_ERROR = 2
EXIT_INTERRUPTED = 130


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of every subcommand; with `command`, only that one's module is imported (the
    others get a bare entry), so a command pays only for the libraries it uses."""
    parser = argparse.ArgumentParser(
        prog="forestfuel",
        description="Forest fuel-load inventory from a Google Earth Studio virtual flight.",
    )
    parser.add_argument("--version", action="version", version=f"forestfuel {__version__}")
    parser.add_argument(
        "--progress",
        choices=("bar", "jsonl", "none"),
        default="bar",
        help="progress on stderr: a bar for people, JSON lines for programs",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        if command is None or name == command:
            importlib.import_module(f"forestfuel_core.cli.{name}").register(subparsers)
        else:
            subparsers.add_parser(name, add_help=False)
    return parser


def _command_in(argv: Sequence[str]) -> str | None:
    """The subcommand named in `argv` (after the global options), or None."""
    tokens = iter(argv)
    for token in tokens:
        if token == "--progress":
            next(tokens, None)
        elif not token.startswith("-"):
            return token if token in COMMANDS else None
    return None


def interruptible(progress_mode: str) -> None:
    """Let SIGINT interrupt a run driven by a program. The program reading jsonl progress (the
    QGIS plugin) cancels with SIGINT, but a shell starts background jobs with SIGINT ignored,
    and an ignored SIGINT would leave the staged files of a cancelled run behind."""
    if (
        progress_mode == "jsonl"
        and threading.current_thread() is threading.main_thread()
        and signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    ):
        signal.signal(signal.SIGINT, signal.default_int_handler)


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_command_in(argv))
    args = parser.parse_args(argv)
    interruptible(args.progress)
    progress = make_progress(args.progress)
    try:
        with log_to(progress):
            return int(args.func(args, progress) or 0)
    except ForestFuelError as exc:
        progress.close()
        print(f"forestfuel: error: {exc}", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        progress.close()
        print("forestfuel: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:  # a bug, or input that no check foresaw: report, never a traceback
        progress.close()
        report = write_crash_report(exc, argv)
        where = f"crash report: {report}" if report else "no crash report could be written"
        print(
            f"forestfuel: internal error: {one_line(exc)} ({where}; please send it to the "
            "developers)",
            file=sys.stderr,
        )
        return EXIT_CRASH
    finally:
        progress.close()
