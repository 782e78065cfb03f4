"""``pbd-bt`` command line. Sub-commands live in :mod:`pbd_bt.commands` (one module per group).

Exit codes: 0 success, 1 the command ran but its result is negative (e.g. a failed run),
2 bad input or usage (a clear message on stderr, no output file written; argument values are
checked when parsed, see :mod:`pbd_bt.cliargs`), 128+N terminated by signal N (SIGTERM, SIGHUP;
temporary files removed). What is guaranteed for bad input: ``docs/input-safety.md``.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from pbd_bt import __version__
from pbd_bt.errors import PbdBtError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pbd-bt",
        description="Programming by demonstration: demonstration -> actions -> behaviour tree -> simulation.")
    parser.add_argument("--version", action="version", version=f"pbd-bt {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    from pbd_bt import commands
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


#: argparse destinations that name output files, per command (``-o/--output`` in every command).
OUTPUT_ARGS = {"run": ("output", "video"), "compile": ("output", "xml"), "show": ("png", "svg"),
               "convert": ("target",), "plot": ("output", "overlay_out"), "evaluate": ("json", "output"),
               "bench": ("json",), "evaluate-rendered": ("report",), "evaluate-clips": ("json", "output")}


def _check_outputs(args: argparse.Namespace) -> None:
    """Before any work: every output target must be (or become) a regular file in a writable
    folder — a device, FIFO, symlink or folder is refused (:func:`pbd_bt.fileio.check_output_path`)."""
    from pbd_bt.fileio import check_output_dir, check_output_path
    for dest in ("out", "report_dir"):  # output folders
        value = getattr(args, dest, None)
        if isinstance(value, str):
            check_output_dir(value, what=f"--{dest.replace('_', '-')}")
    for dest in OUTPUT_ARGS.get(args.command, ("output",)):
        value = getattr(args, dest, None)
        if isinstance(value, str) and value != "-":
            check_output_path(value, what="output" if dest in ("output", "target") else f"--{dest.replace('_', '-')}")


def main(argv: list[str] | None = None) -> int:
    from pbd_bt.fileio import Terminated, install_signal_cleanup
    install_signal_cleanup()  # SIGTERM/SIGHUP unwind the writers: no temporary file is left
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        _check_outputs(args)
        rc = args.func(args)
    except Terminated as exc:
        # the writers have unwound (temporary files deleted); leave at once: tearing down native
        # libraries interrupted mid-work (SAPIEN's renderer) can crash the interpreter's exit
        print(f"pbd-bt {args.command}: {exc}", file=sys.stderr)
        from pbd_bt.fileio import remove_temporaries
        remove_temporaries()
        sys.stdout.flush()
        sys.stderr.flush()
        import os
        os._exit(128 + exc.signum)
    except PbdBtError as exc:
        print(f"pbd-bt {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `pbd-bt show T | head`: the reader left; not an error of ours
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
