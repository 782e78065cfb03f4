"""Open any supported demonstration input: ``*.demo.json``, a KIT Bimanual take folder, an
OpenPose JSON folder (+ COCO detections), or a video (via ``pbd-bt observe``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pbd_bt.observe.demonstration import Demonstration, load_demo
from pbd_bt.errors import InputError

FORMATS = ("demo", "kit-bimacs", "openpose", "something-else")
VIDEO_SUFFIXES = {".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v"}


def detect_format(path: Path) -> str:
    """Autodetect where unambiguous; otherwise an error that lists ``--format`` choices."""
    from pbd_bt.observe.kit import is_kit_dir
    if path.is_file():
        if path.suffix == ".json":
            return _json_format(path)
        if path.suffix.lower() in VIDEO_SUFFIXES:
            raise InputError("this is a video: run `pbd-bt observe VIDEO -o demo.json` first", path=str(path))
        raise InputError("unknown input file type", path=str(path), expected="a *.demo.json file or a folder")
    if not path.exists():
        raise InputError("no such file or directory", path=str(path))
    found = []
    if is_kit_dir(path):
        found.append("kit-bimacs")
    if any(path.glob("*_keypoints.json")):
        found.append("openpose")
    if len(found) == 1:
        return found[0]
    if not found:
        raise InputError("no frames found in this directory", path=str(path),
                         expected="3d_objects/frame_K.json (KIT) or *_keypoints.json (OpenPose)")
    raise InputError(f"ambiguous input ({', '.join(found)})", path=str(path), expected="--format")


def _json_format(path: Path) -> str:
    """``demo`` for a pbd_bt.demo/1 file, ``something-else`` for Something-Else annotations
    (told apart by the first bytes: a demo file is an object with a ``format`` key)."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError:
        return "demo"  # load_demo reports the problem with the path
    if b'"format"' in head:
        return "demo"
    if b'"labels"' in head or b'"box2d"' in head:
        return "something-else"
    return "demo"


def load_input(path: str | Path, fmt: str | None = None, *, fps: float | None = None,
               units: str | None = None, up_axis: str | None = None, project_2d: bool = False,
               detections: str | Path | None = None, classes: str | Path | None = None,
               video: str | None = None, image_size: Any = None, **_: Any) -> Demonstration:
    p = Path(path)
    fmt = fmt or detect_format(p)
    if fmt == "demo":
        return load_demo(p)
    if fmt == "kit-bimacs":
        from pbd_bt.observe.kit import load_kit
        return load_kit(p, fps=fps, units=units, up_axis=up_axis, project=project_2d)
    if fmt == "openpose":
        from pbd_bt.observe.openpose import load_openpose
        return load_openpose(p, detections=detections, classes=classes, fps=fps)
    if fmt == "something-else":
        from pbd_bt.observe.something_else import load_something_else
        return load_something_else(p, video, fps=fps, image_size=tuple(image_size) if image_size else None)
    raise InputError(f"unknown format {fmt!r}", expected=f"one of {list(FORMATS)}")
