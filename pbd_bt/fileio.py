"""Safe file output: temporary files beside the targets, renamed into place only when complete.

Guarantees (``docs/input-safety.md``):

* A target that exists and is not a regular file (a symlink, character or block device, FIFO,
  socket or folder) is never replaced: :func:`check_output_path` refuses it with an
  :class:`~pbd_bt.errors.InputError` (exit code 2) before anything is written. So are a target
  whose parent is a file, and a folder that cannot be written.
* :func:`atomic_path` and the ``write_*_atomic`` helpers write a hidden temporary file in the
  target's folder and rename it onto the target; an error half-way deletes the temporary file and
  leaves any previous file untouched.
* :class:`Outputs` makes several outputs one transaction: every file is produced under a
  temporary name first, and only when all of them are complete are they renamed (in order).
* SIGTERM, SIGHUP, SIGQUIT, SIGUSR1/2, SIGXCPU and SIGINT (:func:`install_signal_cleanup`, done
  by the CLI) raise in the main thread, so the ``finally`` clauses delete the temporary files;
  an ``atexit`` hook removes any that remain. (SIGKILL cannot be caught: nothing can clean up
  after it.)
"""

from __future__ import annotations

import atexit
import json
import os
import signal
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator

from pbd_bt.errors import InputError

#: Temporary files that exist right now (removed on exit or a handled signal).
_LIVE_TEMPS: set[str] = set()


class Terminated(BaseException):
    """The process got SIGTERM/SIGHUP; raised in the main thread so writers unwind and delete
    their temporary files. A ``BaseException`` (like ``KeyboardInterrupt``): no ``except
    Exception`` in a skill or job may swallow it and carry on."""

    def __init__(self, signum: int):
        self.signum = signum
        super().__init__(f"terminated by signal {signal.Signals(signum).name}; nothing was written")


def remove_temporaries() -> None:
    """Delete every temporary output file that still exists (at exit, on a handled signal)."""
    _cleanup_temps()


def _cleanup_temps() -> None:
    for tmp in list(_LIVE_TEMPS):
        try:
            os.unlink(tmp)
        except OSError:
            pass
        _LIVE_TEMPS.discard(tmp)


atexit.register(_cleanup_temps)


def install_signal_cleanup() -> None:
    """Turn the terminating signals that can be caught (SIGTERM, SIGHUP, SIGQUIT, SIGUSR1/2,
    SIGXCPU; SIGINT already raises KeyboardInterrupt) into a :class:`Terminated` exception in the
    main thread, so writers unwind and delete their temporary files. Handlers another program
    installed (not ``SIG_DFL``) are left alone."""
    def handler(signum: int, frame: Any) -> None:
        raise Terminated(signum)

    for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT, signal.SIGUSR1, signal.SIGUSR2, signal.SIGXCPU):
        try:
            if signal.getsignal(sig) in (signal.SIG_DFL, None):
                signal.signal(sig, handler)
        except (ValueError, OSError):  # not the main thread: leave signals alone
            pass


def check_output_path(path: str | os.PathLike, *, what: str = "output", probe: bool = True) -> Path:
    """Refuse an output target that is not (or cannot become) a regular file: a symlink, device,
    FIFO, socket or folder; a parent that is a file; a folder we may not write (``probe``: tried
    by creating and deleting a hidden file in the nearest existing folder, which also catches
    read-only mounts and /proc-like file systems, as root too). Returns the path."""
    target = Path(path)
    if str(path) == "":
        raise InputError(f"{what} path is empty")
    try:
        st = os.lstat(target)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise InputError(f"cannot use {what} path: {exc.strerror or exc}", path=str(target)) from None
    if st is not None:
        if stat.S_ISLNK(st.st_mode):
            raise InputError(f"{what} is a symbolic link; refusing to replace it", path=str(target),
                             expected="a regular file or a new name")
        if stat.S_ISDIR(st.st_mode):
            raise InputError(f"{what} is a folder", path=str(target), expected="a file name")
        if not stat.S_ISREG(st.st_mode):
            kind = ("a character device" if stat.S_ISCHR(st.st_mode) else "a block device" if stat.S_ISBLK(st.st_mode)
                    else "a FIFO" if stat.S_ISFIFO(st.st_mode) else "a socket" if stat.S_ISSOCK(st.st_mode)
                    else "not a regular file")
            raise InputError(f"{what} is {kind}; refusing to replace it", path=str(target),
                             expected="a regular file or a new name")
    parent = target.parent
    for anc in (parent, *parent.parents):
        if anc.exists() or anc.is_symlink():
            if not anc.is_dir():
                raise InputError(f"{what} folder {anc} is not a folder", path=str(target))
            if not os.access(anc, os.W_OK | os.X_OK):
                raise InputError(f"{what} folder {anc} is not writable", path=str(target))
            if probe:
                try:
                    fd, tmp = tempfile.mkstemp(prefix=".pbd_bt_probe.", dir=str(anc))
                    os.close(fd)
                    os.unlink(tmp)
                except OSError as exc:
                    raise InputError(f"{what} folder {anc} is not writable ({exc.strerror or exc})",
                                     path=str(target)) from None
            break
    return target


def check_output_dir(path: str | os.PathLike, *, what: str = "output folder") -> Path:
    """An output folder: an existing folder (a symlink to one is fine) or one that can be
    created; a file, FIFO or device of that name, or an unwritable place, is an InputError."""
    d = Path(path)
    if str(path) == "":
        raise InputError(f"{what} path is empty")
    if d.exists() and not d.is_dir():
        raise InputError(f"{what} exists and is not a folder", path=str(d), expected="a folder")
    if d.is_dir():
        check_output_path(d / ".pbd_bt_check", what=what)
    else:
        check_output_path(d, what=what)
    return d


def _make_temp(target: Path) -> str:
    check_output_path(target)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=target.suffix or ".tmp",
                                   dir=str(target.parent))
    except OSError as exc:
        raise InputError(f"cannot write output: {exc.strerror or exc}", path=str(target)) from None
    _LIVE_TEMPS.add(tmp)
    os.close(fd)
    return tmp


def _drop_temp(tmp: str) -> None:
    try:
        os.unlink(tmp)
    except OSError:
        pass
    _LIVE_TEMPS.discard(tmp)


def _commit(tmp: str, target: Path) -> None:
    check_output_path(target, probe=False)  # again: it may have changed while we wrote
    # mkstemp makes the file private (0600); give it the usual mode for new files
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, target)
    except OSError as exc:
        raise InputError(f"cannot write output: {exc.strerror or exc}", path=str(target)) from None
    _LIVE_TEMPS.discard(tmp)


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; on success rename it onto ``path``.

    Use for writers that want a file name (video encoders, matplotlib): they write the
    temporary path, and only a complete file is renamed into place.
    """
    target = Path(path)
    tmp = _make_temp(target)
    try:
        yield Path(tmp)
        _commit(tmp, target)
    finally:
        _drop_temp(tmp)


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json_atomic(path: str | os.PathLike, data: Any, *, indent: int | None = 1) -> None:
    """Serialise ``data`` as JSON to ``path`` atomically (serialisation errors leave nothing behind)."""
    text = json.dumps(data, indent=indent, allow_nan=False) + "\n"
    write_text_atomic(path, text)


class Outputs:
    """Several outputs as one transaction::

        with Outputs() as out:
            out.text("tree.yaml", yaml_text)
            out.json("report.json", data)
            png = out.path("plot.png")      # a temporary path for writers that want a name
            savefig(png)
        # only here, and only if no exception was raised, are all files renamed into place

    Every target is checked (:func:`check_output_path`) when it is added; on any error (or a
    handled signal) all temporary files are deleted and no target is touched.
    """

    def __init__(self) -> None:
        self._items: list[tuple[str, Path]] = []

    def __enter__(self) -> "Outputs":
        return self

    def path(self, target: str | os.PathLike) -> Path:
        t = Path(target)
        if any(os.path.abspath(t) == os.path.abspath(p) for _, p in self._items):
            raise InputError("the same output is named twice", path=str(t))
        tmp = _make_temp(t)
        self._items.append((tmp, t))
        return Path(tmp)

    def text(self, target: str | os.PathLike, text: str) -> None:
        self.path(target).write_text(text, encoding="utf-8")

    def json(self, target: str | os.PathLike, data: Any, *, indent: int | None = 1) -> None:
        self.text(target, json.dumps(data, indent=indent, allow_nan=False) + "\n")

    def bytes(self, target: str | os.PathLike, data: bytes) -> None:
        self.path(target).write_bytes(data)

    def call(self, target: str | os.PathLike, writer: Callable[[Path], Any]) -> Any:
        """``writer(temporary_path)`` produces the file."""
        return writer(self.path(target))

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        try:
            if exc_type is None:
                for _, target in self._items:  # all targets still fine before the first rename
                    check_output_path(target, probe=False)
                for tmp, target in self._items:
                    _commit(tmp, target)
        finally:
            for tmp, _ in self._items:
                _drop_temp(tmp)


def read_json(path: str | os.PathLike, what: str = "file", expected: str | None = None) -> Any:
    """Parse a JSON file through the reading layer (:func:`pbd_bt.reading.read_json`): a missing,
    empty, binary, oversized, too deeply nested or malformed file is an :class:`InputError`
    naming the file (and the line of a syntax error)."""
    from pbd_bt import reading

    return reading.read_json(path, what=what, expected=expected)
