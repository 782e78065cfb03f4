"""The real BehaviorTree.CPP 4.10 for the conformance test: built once from the bundled sources
(``../shared/tools/build_btcpp.sh``) into ``~/.cache/pbd-bt/btcpp/<hash of the sources and the
script>`` (override the cache root with ``PBD_BT_CACHE``), plus ``tests/btcpp/runner.cpp``
compiled against it (cached by the hash of its source). The first build takes ~6 minutes on two
cores; later runs only check the files exist.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from pbd_bt.tree.btxml import port_text

HERE = Path(__file__).resolve().parent
RUNNER_SRC = HERE / "btcpp" / "runner.cpp"


def cache_root() -> Path:
    return Path(os.environ.get("PBD_BT_CACHE", Path.home() / ".cache" / "pbd-bt")) / "btcpp"


def _digest(*paths: Path) -> str:
    h = hashlib.sha256()
    for path in paths:
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


@dataclass(frozen=True)
class BTCPP:
    prefix: Path
    runner: Path

    def xsd(self, manifest: Path) -> str:
        out = subprocess.run([str(self.runner), str(manifest), "--xsd"], capture_output=True,
                             text=True, timeout=60, check=True)
        return out.stdout

    def run(self, manifest: Path, tree: Path, ticks: int = 3, max_ticks: int = 2000
            ) -> tuple[int, list[str], str]:
        """``(exit code, leaf start order, stderr)`` of ticking ``tree`` in BT.CPP."""
        out = subprocess.run([str(self.runner), str(manifest), str(tree), str(ticks),
                              str(max_ticks)], capture_output=True, text=True, timeout=60)
        starts = [line.split(" ", 1)[1] for line in out.stdout.splitlines()
                  if line.startswith("START ")]
        return out.returncode, starts, out.stderr + out.stdout[-300:]


def ensure_btcpp(tools: Path) -> BTCPP:
    """Build (once) and return BT.CPP and the runner; raises if cmake/g++ or the build fail."""
    script = tools / "build_btcpp.sh"
    sources = sorted(tools.glob("behaviortree_cpp-*-src.tgz"))
    assert script.is_file() and sources, f"BT.CPP sources or build script missing in {tools}"
    for tool in ("cmake", "g++"):
        assert shutil.which(tool), f"{tool} is not installed (scripts/setup.sh installs it)"
    root = cache_root()
    root.mkdir(parents=True, exist_ok=True)
    prefix = root / _digest(*sources, script)
    runner = prefix / f"runner-{_digest(RUNNER_SRC)}"
    with open(root / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # one build at a time (parallel test processes)
        if not (prefix / "lib" / "libbehaviortree_cpp.so").is_file():
            subprocess.run(["nice", "bash", str(script), str(prefix)], check=True,
                           capture_output=True, timeout=3600)
        if not runner.is_file():
            tmp = runner.with_suffix(".tmp")
            subprocess.run(["g++", "-std=c++17", "-O1", str(RUNNER_SRC), f"-I{prefix}/include",
                            f"-L{prefix}/lib", "-lbehaviortree_cpp",
                            f"-Wl,-rpath,{prefix}/lib", "-o", str(tmp)],
                           check=True, capture_output=True, timeout=600)
            tmp.rename(runner)
    return BTCPP(prefix, runner)


def write_manifest(registry, path: Path) -> Path:
    """Every registered skill's ports as the runner reads them (see runner.cpp)."""
    rows = []
    for name in registry.names():
        for port in registry.get(name).ports:
            if port.output:
                mode = "optional"
            elif port.has_default:
                mode = "default"
            else:
                mode = "required" if port.required else "optional"
            default = port_text(port, port.default) if port.has_default else ""
            rows.append("\t".join([name, port.name, "output" if port.output else "input",
                                   port.type_name, mode, default]))
    path.write_text("\n".join(rows) + "\n")
    return path
