"""Problem collection for tree readers and the validator: a log of ValidationErrors with lines.

A :class:`ProblemLog` maps spec paths (``root.sequence[0].params.object``) to source lines, so a
problem found on a spec built from a file names the file and line; it also remembers what the
reader could not read (so the validator does not report the same hole twice).
"""

from __future__ import annotations

from typing import Mapping, Sequence

from pbd_bt.errors import ValidationError


class TreeValidationError(ValidationError):
    """One or more problems in a tree; ``problems`` lists them (each a ValidationError)."""

    def __init__(self, problems: Sequence[ValidationError]):
        self.problems = list(problems)
        first = self.problems[0]
        super().__init__(first.bare_message, path=first.path, line=first.line,
                         expected=first.expected)

    def __str__(self) -> str:
        return "\n".join(str(p) for p in self.problems)


class ProblemLog:
    """Where things are (spec path -> line), and the problems found so far.

    ``file`` names the source in every message; ``incomplete`` holds node paths with children that
    failed to read, ``broken_subtrees`` subtree names whose definition failed to read.
    """

    def __init__(self, file: str | None, lines: Mapping[str, int] | None = None):
        self.file = file
        self.lines: dict[str, int] = dict(lines or {})
        # path -> a mapping read from YAML (key -> (key line, value)): the lines of its keys,
        # looked up when a problem is reported instead of stored one by one while reading
        self.maps: dict[str, Mapping[str, tuple[int, object]]] = {}
        self.incomplete: set[str] = set()
        self.broken_subtrees: set[str] = set()
        self.problems: list[ValidationError] = []
        self._seen: set[tuple[object, str]] = set()

    def own_line(self, path: str) -> int | None:
        """The line recorded for exactly ``path`` (None if none is)."""
        line = self.lines.get(path)
        if line is not None or not self.maps:
            return line
        cut = len(path)
        while cut >= 0:  # keys may hold dots (object names): try every split
            cut = path.rfind(".", 0, cut)
            entries = self.maps.get(path[:cut] if cut >= 0 else "")
            if entries is not None:
                found = entries.get(path[cut + 1:])
                if found is not None:
                    return found[0]
        return None

    def line(self, path: str | None) -> int | None:
        """The line of ``path`` or of its nearest enclosing path that has one."""
        while path:
            line = self.own_line(path)
            if line is not None:
                return line
            cut = max(path.rfind("."), path.rfind("["))
            if cut <= 0:
                break
            path = path[:cut]
        return self.own_line(path) if path else None

    def error(self, path: str | None, message: str, *, line: int | None = None,
              expected: str | None = None) -> None:
        """Record one problem at ``path`` (or at ``line``); duplicates are dropped."""
        line = line if line is not None else self.line(path)
        if line is None and path:  # no line known (a spec built in Python): name the spec path
            message = f"{path}: {message}"
        key = (line, message)
        if key in self._seen:
            return
        self._seen.add(key)
        self.problems.append(ValidationError(message, path=self.file, line=line, expected=expected))

    def sorted_problems(self) -> list[ValidationError]:
        return sorted(self.problems, key=lambda p: (p.line is None, p.line or 0))

    def raise_if_any(self) -> None:
        if self.problems:
            raise TreeValidationError(self.sorted_problems())
