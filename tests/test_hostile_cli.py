"""Hostile input, command by command (issue 12): every crafted case of ``tests/hostile_corpus.py``
runs through the real CLI (:func:`pbd_bt.cli.main`) in ONE subprocess under an address-space
limit (``resource.setrlimit(RLIMIT_AS)``) and a wall-clock timeout; each case asserts

* exit code 2 (bad input or usage), with an ``error`` message on stderr and no traceback;
* bounded time (each case under ``CASE_LIMIT_S``) and memory (the address-space limit holds:
  an expansion or allocation bomb would end in MemoryError, which is a failure here);
* no output written, and a previous output byte-for-byte intact (the issue's clobber cases);
* the messages the issue asks for (the file given is named, control characters are escaped,
  the right format is named).

The cases are many but the subprocess is one, so the whole corpus takes seconds.
"""

from __future__ import annotations

import atexit
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import hostile_corpus  # noqa: E402

HERE = Path(__file__).resolve().parent
#: Address-space limit of the subprocess (bytes): the interpreter with numpy, scipy, yaml,
#: jsonschema, matplotlib, owlready2 and py_trees loaded needs about 1.5 GiB of address space.
AS_LIMIT = 3 * 1024 ** 3
CASE_LIMIT_S = 10.0  # the slowest case takes about 3 s (plot renders the timeline first)
TOTAL_TIMEOUT_S = 240

_ROOT = Path(tempfile.mkdtemp(prefix="pbd_bt_hostile_"))
atexit.register(shutil.rmtree, _ROOT, True)
CASES = hostile_corpus.build(_ROOT / "corpus")
BY_ID = {c.id: c for c in CASES}


def _limit() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (AS_LIMIT, AS_LIMIT))


@pytest.fixture(scope="module")
def results() -> dict:
    cases_file = _ROOT / "cases.json"
    out_file = _ROOT / "results.json"
    cases_file.write_text(json.dumps([c.to_json() for c in CASES]))
    env = dict(os.environ, HOSTILE_CASE_LIMIT_S=str(CASE_LIMIT_S), PYTHONDONTWRITEBYTECODE="1")
    proc = subprocess.run([sys.executable, str(HERE / "hostile_driver.py"), str(cases_file), str(out_file)],
                          cwd=str(_ROOT), env=env, preexec_fn=_limit, capture_output=True, text=True,
                          timeout=TOTAL_TIMEOUT_S)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(out_file.read_text())


def test_corpus_covers_every_class_with_200_cases():
    kinds = Counter(c.cls for c in CASES)
    assert len(CASES) >= 200, len(CASES)
    for cls in ("binary", "depth", "memory", "size", "nonfinite", "overflow", "type", "range", "physics",
                "hang", "tag", "clobber", "args", "silent", "message"):
        assert kinds[cls] >= 1, f"no case of class {cls}"
    commands = Counter(c.argv[0] for c in CASES)
    for cmd in ("import", "recognise", "compile", "evaluate", "plot", "validate", "run", "evaluate-sim",
                "convert", "show", "observe", "render-demo", "demo"):
        assert commands[cmd] >= 1, f"no case for {cmd}"


@pytest.mark.parametrize("cid", list(BY_ID))
def test_hostile_case(results, cid):
    case = BY_ID[cid]
    res = results[cid]
    assert res["traceback"] is None, res["traceback"]
    assert "Traceback (most recent call last)" not in res["stderr"], res["stderr"]
    assert res["rc"] in case.expect_rc, f"exit {res['rc']}; stderr: {res['stderr']!r}; stdout: {res['stdout'][-800:]!r}"
    assert "error" in res["stderr"].lower() or "INVALID" in res["stderr"], res["stderr"]  # a message
    assert res["seconds"] < CASE_LIMIT_S
    for p in case.absent:
        assert not os.path.lexists(p), f"{p} was written"
    for p, content in case.intact.items():
        assert Path(p).read_bytes() == content, f"{p} was replaced"
    for s in case.stderr_has:
        assert s in res["stderr"], (s, res["stderr"])
    for s in case.stderr_not:
        assert s not in res["stderr"], (s, res["stderr"])


def test_no_temporary_files_left(results):
    """Every writer renames or deletes its temporary file (``.<name>.XXXX``), whatever failed."""
    left = [str(p) for p in (_ROOT / "corpus").rglob(".*") if p.is_file()]
    assert left == []


def test_memory_stayed_bounded(results):
    """The address-space limit held and peak memory stayed far below it (no case blew up)."""
    peak = max(r["maxrss_mb"] for r in results.values())
    assert peak < 1024, peak  # MB, for all cases together (about 200-300 MB measured)
