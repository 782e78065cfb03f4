"""Find a Vulkan driver SAPIEN's renderer accepts, and point this process at it.

Physics needs no Vulkan; only rendering (videos) does. SAPIEN 3 rejects Debian 12's own lavapipe
(Mesa 22); a Mesa >= 25 lavapipe (``scripts/setup_vulkan.sh`` installs it from bookworm-backports)
works on CPU. :func:`prepare_vulkan` must run before ``sapien.render`` creates its device, i.e.
before the first render system / camera is made. It sets ``VK_ICD_FILENAMES`` for this process
only (never globally), and leaves an existing ``VK_ICD_FILENAMES`` alone.
"""

from __future__ import annotations

import glob
import json
import os
import re
import subprocess
from pathlib import Path

from pbd_bt.errors import PbdBtError

ICD_DIRS = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d", "/usr/local/share/vulkan/icd.d")


class RenderUnavailable(PbdBtError):
    """No Vulkan driver usable for rendering (run ``bash scripts/setup_vulkan.sh``)."""


def _mesa_major() -> int | None:
    """Major version of the installed mesa-vulkan-drivers package (Debian), or None."""
    try:
        out = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "mesa-vulkan-drivers"],
                             capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    m = re.match(r"(?:\d+:)?(\d+)\.", out.stdout.strip())
    return int(m.group(1)) if m else None


def find_icd() -> str | None:
    """Path of an ICD json to use: a proprietary GPU driver's (nvidia) if present, else a Mesa >= 25
    lavapipe's; None if neither exists."""
    files = []
    for d in ICD_DIRS:
        files += sorted(glob.glob(os.path.join(d, "*.json")))
    for f in files:
        if "nvidia" in os.path.basename(f):
            return f
    lvp = [f for f in files if os.path.basename(f).startswith("lvp_icd")]
    if not lvp:
        return None
    major = _mesa_major()
    if major is not None and major < 25:
        return None
    for f in lvp:
        try:
            json.loads(Path(f).read_text())
        except (OSError, ValueError):
            continue
        return f
    return None


def prepare_vulkan() -> str:
    """Set ``VK_ICD_FILENAMES`` (if unset) to a usable driver; return the ICD in use.

    Raises :class:`RenderUnavailable` when none is installed.
    """
    cur = os.environ.get("VK_ICD_FILENAMES")
    if cur:
        return cur
    icd = find_icd()
    if icd is None:
        raise RenderUnavailable("no usable Vulkan driver for rendering (SAPIEN needs Mesa >= 25 lavapipe "
                                "or a GPU driver); run: bash scripts/setup_vulkan.sh")
    os.environ["VK_ICD_FILENAMES"] = icd
    return icd
