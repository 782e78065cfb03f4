"""Error types. Every error a user can cause says where (file, line or frame) and what was expected."""

from __future__ import annotations


class PbdBtError(Exception):
    """Base class of all errors pbd-bt raises on purpose (the CLI turns them into exit code 2)."""


class InputError(PbdBtError):
    """Bad input: a file that is missing, malformed or inconsistent.

    ``path``, ``line`` and ``frame`` locate the problem; ``expected`` says what should have been there.
    """

    def __init__(self, message: str, *, path: str | None = None, line: int | None = None,
                 frame: int | None = None, expected: str | None = None):
        self.path, self.line, self.frame, self.expected = path, line, frame, expected
        self.bare_message = message
        where = []
        if path is not None:
            where.append(str(path) + (f":{line}" if line is not None else ""))
        if frame is not None:
            where.append(f"frame {frame}")
        text = (", ".join(where) + ": " if where else "") + message
        if expected:
            text += f" (expected {expected})"
        super().__init__(text)


class ValidationError(InputError):
    """A tree, scene or demonstration file that parses but breaks the schema or the registry."""
