"""Errors a user can act on. The CLI prints them without a traceback and exits non-zero."""

from __future__ import annotations

from pathlib import Path


class ForestFuelError(Exception):
    """Base class: something in the user's input or set-up is wrong, and the message says what."""


class InputError(ForestFuelError):
    """Bad input data. Names the file and, where it applies, the field inside it."""

    def __init__(self, message: str, path: str | Path | None = None, field: str | None = None):
        self.message = message
        self.path = Path(path) if path is not None else None
        self.field = field
        super().__init__(str(self))

    def __str__(self) -> str:
        where = [str(part) for part in (self.path, self.field) if part is not None]
        return ": ".join([*where, self.message])


class DegenerateInputError(InputError):
    """Input that is well formed but geometrically unusable (too few or collinear cameras, ...)."""
