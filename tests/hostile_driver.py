"""Runs many CLI cases in ONE process (started by tests/test_hostile_cli.py under an address-space
limit): ``python hostile_driver.py CASES.json RESULTS.json``.

Each case is ``{"id", "argv", "cwd"}``; :func:`pbd_bt.cli.main` runs in-process with stdout and
stderr captured, ``SystemExit`` (argparse) caught, any other exception recorded with its
traceback, and a per-case wall-clock limit (SIGALRM). Results: ``{"id": {"rc", "stderr",
"stdout", "seconds", "traceback", "maxrss_mb"}}``.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import resource
import signal
import sys
import time
import traceback


class CaseTimeout(BaseException):
    pass


def _peak_rss_mb() -> float:
    """This process's own peak resident set (VmHWM). Not ``getrusage().ru_maxrss``: Linux carries
    the high-water mark of the pre-exec image across fork + exec, so a driver started from a large
    pytest process would report the parent's size."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _alarm(signum, frame):
    raise CaseTimeout()


def main() -> int:
    cases = json.load(open(sys.argv[1]))
    limit_s = float(os.environ.get("HOSTILE_CASE_LIMIT_S", "20"))
    from pbd_bt.cli import main as cli_main

    signal.signal(signal.SIGALRM, _alarm)
    results = {}
    home = os.getcwd()
    for case in cases:
        out, err = io.StringIO(), io.StringIO()
        tb = None
        rc = None
        os.chdir(case.get("cwd") or home)
        t0 = time.perf_counter()
        signal.setitimer(signal.ITIMER_REAL, limit_s)
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                rc = cli_main(case["argv"])
        except SystemExit as exc:  # argparse usage errors
            rc = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
        except CaseTimeout:
            tb = f"timeout after {limit_s} s"
        except BaseException:  # noqa: BLE001 - everything else is a finding
            tb = traceback.format_exc()
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        results[case["id"]] = {
            "rc": rc, "stdout": out.getvalue()[-4000:], "stderr": err.getvalue()[-4000:],
            "seconds": time.perf_counter() - t0, "traceback": tb,
            "maxrss_mb": _peak_rss_mb(),
        }
    os.chdir(home)
    with open(sys.argv[2], "w") as f:
        json.dump(results, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
