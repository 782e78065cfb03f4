"""Downloadable model files and the local model cache (``pbd-bt models fetch``).

Models are never downloaded at run time: ``pbd-bt observe`` uses what is in the cache
(``~/.cache/pbd-bt/models``, or ``$PBD_BT_CACHE/models``, or ``$XDG_CACHE_HOME/pbd-bt/models``)
and says how to fetch it when it is missing. A download is written beside its final name and
renamed into place only after its size (and sha256, when pinned) is verified.
"""

from __future__ import annotations

import hashlib
import os
import sys
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path

from pbd_bt.errors import PbdBtError
from pbd_bt.fileio import atomic_path


@dataclass(frozen=True)
class ModelAsset:
    name: str
    url: str
    filename: str
    size: int                 # bytes, pinned
    sha256: str | None        # pinned digest; None: not known yet (the size is verified instead)
    description: str


MODELS: dict[str, ModelAsset] = {
    "yolox_nano": ModelAsset(
        name="yolox_nano",
        url="https://github.com/Megvii-BaseDetection/YOLOX/releases/download/0.1.1rc0/yolox_nano.onnx",
        filename="yolox_nano.onnx",
        size=3_659_407,
        # The digest of the official release asset could not be computed where this was written
        # (no network); pin it here once known. Until then the pinned size is verified and the
        # digest of the downloaded file is printed.
        sha256=None,
        description="YOLOX-Nano, COCO 80 classes, 416x416 input (Megvii, Apache-2.0)",
    ),
    "object_localizer": ModelAsset(
        name="object_localizer",
        url="https://github.com/Kazuhito00/Mobile-Object-Localizer-Sample/raw/"
            "2372316/model/object_detection_mobile_object_localizer_v1_1_default_1.onnx",
        filename="mobile_object_localizer_v1_192.onnx",
        size=2_030_437,
        sha256="78c8904bacec020a4ff0bc78d564c93e95c8630c09ef01eeda6f5e35c43fb38d",
        description="Mobile Object Localizer v1 (Google, class-agnostic boxes, 192x192 input, Apache-2.0) "
                    "for object discovery",
    ),
}
DEFAULT_MODEL = "yolox_nano"


class ModelFetchError(PbdBtError):
    """A model could not be downloaded or failed verification."""


def cache_dir() -> Path:
    if os.environ.get("PBD_BT_CACHE"):
        return Path(os.environ["PBD_BT_CACHE"]) / "models"
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "pbd-bt" / "models"


def cached_path(name: str = DEFAULT_MODEL) -> Path:
    return cache_dir() / MODELS[name].filename


def default_model_path(name: str = DEFAULT_MODEL) -> Path:
    """The cached default detector, or an error saying how to get it."""
    p = cached_path(name)
    if not p.is_file():
        raise ModelFetchError(
            f"the default object detector {name} is not in the model cache ({p}); run "
            f"`pbd-bt models fetch {name}` (downloads {MODELS[name].url}), or pass "
            "--detector MODEL.onnx / --detector colour:CONFIG.yaml / --detector none")
    return p


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def fetch(name: str = DEFAULT_MODEL, *, dest_dir: str | Path | None = None, url: str | None = None,
          timeout: float = 60.0, force: bool = False, progress: bool = True) -> Path:
    """Download model ``name`` into the cache (or ``dest_dir``); returns its path.

    Verifies the pinned size, and the pinned sha256 when there is one. ``url`` overrides the
    download address (a mirror); the file must still match the pins.
    """
    if name not in MODELS:
        raise ModelFetchError(f"unknown model {name!r}; known: {', '.join(MODELS)}")
    asset = MODELS[name]
    target = Path(dest_dir) / asset.filename if dest_dir else cached_path(name)
    if target.is_file() and not force:
        if target.stat().st_size == asset.size and (asset.sha256 is None or sha256_of(target) == asset.sha256):
            return target
    src = url or asset.url
    hint = f"download it by hand (e.g. curl -L -o {target} {asset.url}) or pass --detector MODEL.onnx"
    h = hashlib.sha256()
    n = 0
    try:
        with atomic_path(target) as tmp:
            try:
                resp = urllib.request.urlopen(src, timeout=timeout)  # noqa: S310 - https URL pinned above
            except (urllib.error.URLError, OSError, ValueError) as exc:
                reason = getattr(exc, "reason", exc)
                raise ModelFetchError(f"cannot download {name} from {src}: {reason}; {hint}") from None
            bar = None
            if progress:
                from tqdm import tqdm
                bar = tqdm(total=asset.size, unit="B", unit_scale=True, desc=asset.filename, file=sys.stderr,
                           disable=None)
            with resp, open(tmp, "wb") as f:
                while True:
                    try:
                        chunk = resp.read(1 << 16)
                    except (OSError, urllib.error.URLError) as exc:
                        raise ModelFetchError(f"download of {name} from {src} broke off after {n} bytes: {exc}; "
                                              f"{hint}") from None
                    if not chunk:
                        break
                    f.write(chunk)
                    h.update(chunk)
                    n += len(chunk)
                    if n > asset.size * 2:
                        raise ModelFetchError(f"{src} sends more than {2 * asset.size} bytes; not the {name} model")
                    if bar is not None:
                        bar.update(len(chunk))
            if bar is not None:
                bar.close()
            if n != asset.size:
                raise ModelFetchError(f"downloaded {n} bytes from {src}, expected {asset.size} (pinned size of "
                                      f"{asset.filename}); nothing was saved")
            digest = h.hexdigest()
            if asset.sha256 is not None and digest != asset.sha256:
                raise ModelFetchError(f"sha256 of the download from {src} is {digest}, expected {asset.sha256}; "
                                      "nothing was saved")
            if asset.sha256 is None:
                print(f"pbd-bt: note: {asset.filename}: size verified ({n} bytes); no sha256 pinned yet — "
                      f"sha256 of this download: {digest}", file=sys.stderr)
    except OSError as exc:
        raise ModelFetchError(f"cannot write {target}: {exc}") from None
    return target
