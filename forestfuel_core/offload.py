"""Work that holds the GIL, run in a second Python process beside the engine's own.

GDAL's polygonize (through rasterio) and matplotlib hold the GIL, so a second thread cannot
share their work with the first; a second interpreter can. `Offload` starts one child
interpreter at once (`_serve`: it imports `preload` while the caller goes on), and
`submit(function, *args)` runs a module-level function there, returning a
`concurrent.futures.Future` of its result; tasks run one after another, their arguments and
results pickled (protocol 5) through the child's stdin and stdout. The child is a plain
interpreter, not multiprocessing: its spawn re-runs the caller's main script, which a user's
batch script without a ``__main__`` guard does not survive.

`Offload(processes=1)` runs every function inline (in `submit`, before it returns), so a
caller writes one code path for both; so does an interpreter that cannot start itself again
(an embedded Python whose ``sys.executable`` is the host application). Exceptions a function
raises in the child reach the caller; a child that ends (killed for memory, a module it
cannot import) is only a warning: its task and every later one run in this process.
"""

from __future__ import annotations

import contextlib
import logging
import os
import pickle
import signal
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, BinaryIO, TypeVar

T = TypeVar("T")

log = logging.getLogger(__name__)

STDERR_TAIL_CHARS = 2000
"""How much of a failed child's stderr its warning quotes."""
_BOOTSTRAP = (
    f"import sys; sys.path.insert(0, {str(Path(__file__).resolve().parents[1])!r}); "
    "from forestfuel_core.offload import _serve; _serve(sys.argv[1:])"
)
"""The child's program: this very copy of the package (the caller may have found it on a
path of its own), and not the current folder first (-P), which could shadow a library."""


def can_start_python() -> bool:
    """Whether ``sys.executable`` is a Python interpreter this process can start again."""
    executable = Path(sys.executable or "")
    return executable.name.startswith("python") and os.access(executable, os.X_OK)


class Offload:
    """A child interpreter beside this one when `processes` >= 2 (and one can be started),
    importing the modules `preload` from the start; else none, and every function runs
    inline. Use as a context manager: leaving it waits for the tasks and ends the child."""

    def __init__(self, processes: int = 2, preload: Sequence[str] = ()) -> None:
        self.children = 1 if processes >= 2 and can_start_python() else 0
        self._child: subprocess.Popen | None = None
        self._pool: ThreadPoolExecutor | None = None
        if self.children:
            self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 (closed in __exit__)
            self._child = subprocess.Popen(
                [sys.executable, "-P", "-c", _BOOTSTRAP, *preload],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=self._stderr,
            )
            self._pool = ThreadPoolExecutor(1)  # the child's tasks, in order

    def submit(self, function: Callable[..., T], *args: Any) -> Future[T]:
        """`function(*args)` in the child (inline without one), returning once the child has
        the arguments (so after the task before it has finished: the child runs one at a
        time); the Future raises what it raised. `function` must be importable by name
        (module level), as pickle requires."""
        if self._pool is None or not self.children:
            future: Future[T] = Future()
            try:
                future.set_result(function(*args))
            except Exception as exc:  # the caller meets it at .result(), as from a child
                future.set_exception(exc)
            return future
        sent = threading.Event()
        future = self._pool.submit(self._run, function, args, sent)
        # the arguments are passed before the caller goes on: work that holds the GIL
        # (GDAL's polygonize, for seconds) would stall the thread that writes them
        sent.wait()
        return future

    def _run(self, function: Callable[..., T], args: tuple, sent: threading.Event) -> T:
        child = self._child
        assert child is not None and child.stdin is not None and child.stdout is not None
        try:
            try:
                _send(child.stdin, (function, args))
            finally:
                sent.set()
            ok, value = _receive(child.stdout)
        except (EOFError, OSError, pickle.UnpicklingError) as exc:
            # the helper only saves time: a run one process can do goes on without it
            self.children = 0
            child.kill()
            child.wait()
            self._stderr.seek(0)
            tail = self._stderr.read().decode(errors="replace")[-STDERR_TAIL_CHARS:]
            log.warning(
                f"the helper process ended (exit status {child.returncode}) before "
                f"{function.__qualname__} was done; going on in this process: "
                f"{tail.strip() or repr(exc)}"
            )
            return function(*args)
        if not ok:
            raise value
        return value

    def __enter__(self) -> Offload:
        return self

    def __exit__(self, *exc_info: object) -> None:
        if self._pool is None or self._child is None:
            return
        self._pool.shutdown(wait=True)
        if self._child.stdin is not None:
            with contextlib.suppress(OSError):  # a child that died has no stdin to flush
                self._child.stdin.close()  # the child's end of tasks
        self._child.wait()
        self._stderr.close()


def _serve(preload: Sequence[str]) -> None:
    """The child: import `preload`, then (function, args) from stdin after another until it
    closes, each answered with (ok, result or exception) on stdout. Whatever the functions or
    a library print goes to stderr, not into the answers."""
    import importlib

    # Ctrl-C reaches the whole process group: the caller is interrupted and ends this child
    # (closing its stdin) once the task under way is done; interrupted here, the child
    # would look to the caller like one that died
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    answers = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    sys.stdout = sys.stderr
    for module in preload:
        importlib.import_module(module)
    while True:
        try:
            function, args = _receive(sys.stdin.buffer)
        except EOFError:
            return
        try:
            outcome: tuple[bool, Any] = (True, function(*args))
        except Exception as exc:
            outcome = (False, exc)
        try:
            _send(answers, outcome)
        except Exception as exc:  # what does not pickle reaches the caller as text
            what = outcome[1] if not outcome[0] else exc
            _send(answers, (False, RuntimeError(f"{type(what).__name__}: {what}")))


def _send(stream: BinaryIO, value: object) -> None:
    """`value` pickled, after its length: the reader takes the whole message before it
    unpickles it, so a sender is never held up by imports the unpickling does."""
    payload = pickle.dumps(value, protocol=5)
    stream.write(len(payload).to_bytes(8, "little"))
    stream.write(payload)
    stream.flush()


def _receive(stream: BinaryIO) -> Any:
    """The next message `_send` wrote; EOFError when the stream ends before one."""
    header = stream.read(8)
    size = int.from_bytes(header, "little") if len(header) == 8 else -1
    payload = stream.read(size) if size >= 0 else b""
    if size < 0 or len(payload) != size:
        raise EOFError("the stream ended inside a message" if header else "no more messages")
    return pickle.loads(payload)
