"""A small reader of WordNet 3.0's noun database (Debian's ``wordnet-base``: ``index.noun``,
``data.noun`` under ``/usr/share/wordnet``).

Why not nltk: nltk's ``WordNetCorpusReader`` insists on ``lexnames`` and ``index.sense``, which
Debian's ``wordnet-base`` does not ship (they come with nltk's own downloadable corpus, which is
not an offline Debian package). Nouns and their hypernyms are all this project needs, and the
two files' formats are simple and stable (``wndb(5WN)``), so they are read directly:

* ``index.noun``: sorted lines ``lemma pos synset_cnt p_cnt [ptr...] sense_cnt tagsense_cnt
  offset...`` - the offsets are the lemma's senses, most frequent first;
* ``data.noun``: a line per synset at byte ``offset``: ``offset lex_filenum ss_type w_cnt(hex)
  word lex_id ... p_cnt ptr... | gloss``, where a pointer ``@`` (hypernym) or ``@i`` (instance
  hypernym) names the parent synset's offset.

Look-ups are bounded: a lemma is found by binary search in ``index.noun`` (memory-mapped, no full
read) and a synset by seeking to its offset; lines longer than 64 KiB are rejected.
"""

from __future__ import annotations

import mmap
import os
import re
import threading
from dataclasses import dataclass
from pathlib import Path

__all__ = ["WORDNET_DIR", "Synset", "WordNet", "WordNetMissing"]

#: Where Debian's ``wordnet-base`` installs the database (override: ``PBD_BT_WORDNET_DIR``).
WORDNET_DIR = Path(os.environ.get("PBD_BT_WORDNET_DIR", "/usr/share/wordnet"))
_MAX_LINE = 1 << 16
_LEMMA_OK = re.compile(r"^[a-z0-9][a-z0-9_.'\-]*$")


class WordNetMissing(RuntimeError):
    """The WordNet files are not installed (``apt-get install wordnet-base``)."""


@dataclass(frozen=True)
class Synset:
    """One noun synset: ``offset`` in data.noun, its ``words`` (lemmas, underscores for spaces),
    ``hypernyms`` (offsets of ``@`` and ``@i`` pointers) and its ``gloss``."""

    offset: int
    words: tuple[str, ...]
    hypernyms: tuple[int, ...]
    gloss: str

    @property
    def name(self) -> str:
        """Readable id in nltk's style without the sense number: ``cup.n`` -> here ``cup@<offset>``
        would be unreadable, so the first lemma and the offset: ``cup(03147509)``."""
        return f"{self.words[0]}({self.offset:08d})"


class WordNet:
    """Noun look-ups in one WordNet database folder (thread-safe, files opened lazily)."""

    def __init__(self, folder: str | Path = WORDNET_DIR):
        self.folder = Path(folder)
        self._lock = threading.Lock()
        self._index: mmap.mmap | None = None
        self._data: mmap.mmap | None = None
        self._synsets: dict[int, Synset] = {}
        self._senses: dict[str, tuple[int, ...]] = {}
        self._tagged: dict[str, int] = {}

    @property
    def available(self) -> bool:
        return (self.folder / "index.noun").is_file() and (self.folder / "data.noun").is_file()

    def _open(self) -> tuple[mmap.mmap, mmap.mmap]:
        if self._index is None or self._data is None:
            if not self.available:
                raise WordNetMissing(f"WordNet 3.0 noun files not found in {self.folder} "
                                     "(install Debian's wordnet-base: apt-get install wordnet-base)")
            with open(self.folder / "index.noun", "rb") as f:
                self._index = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
            with open(self.folder / "data.noun", "rb") as f:
                self._data = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        return self._index, self._data

    @staticmethod
    def _line_at(buf: mmap.mmap, pos: int) -> tuple[bytes, int, int]:
        """The line containing byte ``pos``: (line, start, end)."""
        start = buf.rfind(b"\n", 0, pos) + 1
        end = buf.find(b"\n", pos)
        end = len(buf) if end < 0 else end
        if end - start > _MAX_LINE:
            raise ValueError(f"WordNet line at byte {start} is longer than {_MAX_LINE} bytes")
        return buf[start:end], start, end

    def senses(self, lemma: str) -> tuple[int, ...]:
        """Offsets of the noun senses of ``lemma`` (spaces as underscores; case ignored), most frequent first; () if WordNet does not know it."""
        key = re.sub(r"\s+", "_", lemma.strip().casefold())
        if not key or not _LEMMA_OK.match(key) or len(key) > 100:
            return ()
        with self._lock:
            if key in self._senses:
                return self._senses[key]
            idx, _ = self._open()
            want = key.encode("ascii", "ignore")
            lo, hi = 0, len(idx)
            found: tuple[int, ...] = ()
            # binary search over byte positions; header lines start with two spaces (sort first)
            while lo < hi:
                mid = (lo + hi) // 2
                line, start, end = self._line_at(idx, mid)
                if line.startswith(b"  "):
                    lo = end + 1
                    continue
                word = line.split(b" ", 1)[0]
                if word == want:
                    parts = line.split()
                    try:
                        p_cnt = int(parts[3])
                        n_sense = int(parts[2])
                        offs = parts[4 + p_cnt + 2:]
                        found = tuple(int(o) for o in offs[:n_sense])
                        tagged = int(parts[4 + p_cnt + 1])
                    except (IndexError, ValueError):
                        found, tagged = (), 0
                    if len(self._tagged) < 50_000:
                        self._tagged[key] = tagged
                    break
                if word < want:
                    lo = end + 1
                else:
                    hi = start
            if len(self._senses) < 50_000:
                self._senses[key] = found
            return found

    def tagged_senses(self, lemma: str) -> int:
        """How many of ``lemma``'s senses (the first ones) were seen in WordNet's tagged corpus
        (``tagsense_cnt``): the senses people actually use; 0 when none or unknown."""
        key = re.sub(r"\s+", "_", lemma.strip().casefold())
        if not self.senses(lemma):
            return 0
        return self._tagged.get(key, 0)

    def base_forms(self, word: str) -> list[str]:
        """Singular candidates of a plural noun (WordNet's morphy rules for nouns, without the
        exception list): ``keys`` -> ``key``, ``boxes`` -> ``box``, ``batteries`` -> ``battery``."""
        w = word.strip().casefold()
        out = []
        for suf, rep in (("ses", "s"), ("xes", "x"), ("zes", "z"), ("ches", "ch"), ("shes", "sh"),
                         ("men", "man"), ("ies", "y"), ("s", "")):
            if w.endswith(suf) and len(w) > len(suf) + 1:
                out.append(w[: -len(suf)] + rep)
        return [c for c in dict.fromkeys(out) if self.senses(c)]

    def synset(self, offset: int) -> Synset:
        """The synset at byte ``offset`` of data.noun (ValueError if none starts there)."""
        with self._lock:
            s = self._synsets.get(offset)
            if s is not None:
                return s
            _, data = self._open()
            if not 0 <= offset < len(data) or (offset > 0 and data[offset - 1:offset] != b"\n"):
                raise ValueError(f"no WordNet noun synset at offset {offset}")
            end = data.find(b"\n", offset)
            end = len(data) if end < 0 else end
            if end - offset > _MAX_LINE:
                raise ValueError(f"WordNet synset line at {offset} is too long")
            line = data[offset:end].decode("utf-8", "replace")
            head, _, gloss = line.partition(" | ")
            parts = head.split()
            try:
                if int(parts[0]) != offset:
                    raise ValueError
                w_cnt = int(parts[3], 16)
                words = tuple(parts[4 + 2 * i].casefold() for i in range(w_cnt))
                k = 4 + 2 * w_cnt
                p_cnt = int(parts[k])
                hyper = []
                for i in range(p_cnt):
                    sym, off, pos = parts[k + 1 + 4 * i: k + 4 + 4 * i]
                    if sym in ("@", "@i") and pos == "n":
                        hyper.append(int(off))
            except (IndexError, ValueError):
                raise ValueError(f"malformed WordNet synset line at offset {offset}") from None
            # adjective markers such as "(p)" are not part of the lemma
            words = tuple(re.sub(r"\(\w+\)$", "", w) for w in words)
            s = Synset(offset, words, tuple(hyper), gloss.strip())
            if len(self._synsets) < 200_000:
                self._synsets[offset] = s
            return s

    def hypernym_paths(self, offset: int, max_depth: int = 20) -> dict[int, tuple[int, ...]]:
        """Every ancestor of ``offset`` (itself included) with the shortest path to it
        (breadth first: ``{ancestor: (offset, parent, ..., ancestor)}``)."""
        out: dict[int, tuple[int, ...]] = {offset: (offset,)}
        frontier = [offset]
        for _ in range(max_depth):
            nxt = []
            for o in frontier:
                for h in self.synset(o).hypernyms:
                    if h not in out:
                        out[h] = out[o] + (h,)
                        nxt.append(h)
            if not nxt:
                break
            frontier = nxt
        return out
