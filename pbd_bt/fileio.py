"""Atomic file output: write to a temporary file beside the target, then rename.

A crash or an error half-way never leaves a half-written file under the final name.
"""

from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; on success rename it onto ``path``.

    Use for writers that want a file name (video encoders, matplotlib): they write the
    temporary path, and only a complete file is renamed into place.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=target.suffix or ".tmp",
                               dir=str(target.parent))
    os.close(fd)
    try:
        yield Path(tmp)
        # mkstemp makes the file private (0600); give it the usual mode for new files
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json_atomic(path: str | os.PathLike, data: Any, *, indent: int | None = 1) -> None:
    """Serialise ``data`` as JSON to ``path`` atomically (serialisation errors leave nothing behind)."""
    text = json.dumps(data, indent=indent, allow_nan=False) + "\n"
    write_text_atomic(path, text)


def read_json(path: str | os.PathLike, what: str = "file", expected: str | None = None) -> Any:
    """Parse a JSON file; a missing, empty or malformed file is an :class:`InputError` naming the
    file (and the line of a syntax error)."""
    from pbd_bt.errors import InputError
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{what} not found", path=str(p)) from None
    except IsADirectoryError:
        raise InputError(f"{what} is a folder", path=str(p), expected=expected) from None
    if not text.strip():
        raise InputError(f"{what} is empty", path=str(p), expected=expected)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON: {exc.msg}", path=str(p), line=exc.lineno) from None
