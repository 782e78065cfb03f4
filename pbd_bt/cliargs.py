"""Argument types for the command line: every number is checked when the arguments are parsed
(finite, in range, an integer where one is meant), so a bad value is a usage error (exit code 2)
before any work starts. Used by :mod:`pbd_bt.commands`; imports nothing of the pipeline."""

from __future__ import annotations

import argparse
import math
from typing import Callable

#: Largest integer any count-like argument accepts (seeds, frame counts, ticks).
MAX_COUNT = 2 ** 31 - 1


def number(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
           integer: bool = False, what: str = "") -> Callable[[str], float | int]:
    """An argparse ``type=``: a finite float (or int) in [lo, hi] (``lo_open``: (lo, hi])."""
    kind = "an integer" if integer else "a number"
    fmt = (lambda v: str(int(v))) if integer else (lambda v: f"{v:g}")
    lo_s = "-inf" if lo is None else fmt(lo)
    hi_s = "inf" if hi is None else fmt(hi)
    rng = f"{'(' if lo_open else '['}{lo_s}, {hi_s}]"
    desc = f"{kind} in {rng}" if lo is not None or hi is not None else kind

    def conv(text: str) -> float | int:
        try:
            if integer:
                v: float | int = int(text, 10)
            else:
                v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {desc}") from None
        if not integer and not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{text!r} is not finite (expected {desc})")
        if (lo is not None and (v <= lo if lo_open else v < lo)) or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(f"{text} is out of range (expected {desc})")
        return v

    conv.__name__ = what or ("integer" if integer else "number")
    return conv


def positive_int(hi: int = MAX_COUNT) -> Callable[[str], int]:
    """An integer 1..hi."""
    return number(1, hi, integer=True, what="positive integer")  # type: ignore[return-value]


def nonneg_int(hi: int = MAX_COUNT) -> Callable[[str], int]:
    """An integer 0..hi."""
    return number(0, hi, integer=True, what="non-negative integer")  # type: ignore[return-value]


def positive(hi: float | None = None) -> Callable[[str], float]:
    """A finite number > 0 (and <= hi)."""
    return number(0.0, hi, lo_open=True, what="positive number")  # type: ignore[return-value]


def fraction() -> Callable[[str], float]:
    """A finite number in [0, 1]."""
    return number(0.0, 1.0, what="fraction")  # type: ignore[return-value]


#: Frame rates of any camera (0 < fps <= 1000).
fps = positive(1000.0)
#: Seeds: numpy accepts 0 .. 2**32-1 for its legacy seeding; we keep to 0 .. 2**31-1.
seed = nonneg_int()


def output_path(text: str) -> str:
    """An output file name: not empty."""
    if not text or not text.strip():
        raise argparse.ArgumentTypeError("an empty output path")
    return text
