"""Settings of video observation (:func:`pbd_bt.observe.video.observe_video`), one frozen dataclass.

The defaults were chosen to run at >= 30 fps on 640x480 video with 2 CPU cores: mediapipe Hands
(lite) on every frame (~10 ms), YOLOX-Nano (~10 ms idle, 30-40 ms on busy cores) on every other
frame (objects on a table move slowly; the tracker interpolates the frame between), Pose (~20 ms)
only on frames where the hand model found no hand. Measured on a 640x480 clip, 2 shared cores:
about 60 fps idle, 26-62 fps (median 44) with the cores busy with other work; the detector on every
frame: 47 fps idle, 20-32 fps busy. ``meta["processing_fps"]`` of every result records the rate.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any, Mapping

from pbd_bt.observe.discovery import DiscoveryConfig
from pbd_bt.observe.relocation import RelocationConfig
from pbd_bt.observe.tracker import HandSideConfig, TrackerConfig

POSE_MODES = ("fallback", "on", "off")
CLASS_FILTERS = ("ontology", "all")


def _plain(v: Any) -> Any:
    """Nested dataclasses -> dicts (JSON-ready meta)."""
    if hasattr(v, "__dataclass_fields__"):
        return {g.name: _plain(getattr(v, g.name)) for g in fields(v)}
    return v


@dataclass(frozen=True)
class PerceptionConfig:
    hands: str = "mediapipe"          # mediapipe | mediapipe-full | colour:CONFIG.yaml | none
    pose: str = "fallback"            # fallback: Pose only where Hands found no hand | on | off
    #: a second hand model (mediapipe's full one) where the lite one found fewer than two hands
    #: (:class:`~pbd_bt.observe.video.LostHandSearch`): mediapipe-full | off
    lost_hands: str = "mediapipe-full"
    lost_hands_every: int = 2         # ... searching on every N-th such frame until it follows a hand
    detector: str | None = None       # None: YOLOX-Nano from the model cache | MODEL.onnx | colour:CFG | none
    classes: str | None = None        # class-name file for the detector
    layout: str = "auto"              # ONNX output layout (auto | yolox | yolov5 | yolov8 | end2end)
    conf: float = 0.3                 # score threshold: boxes above start tracks (the detector runs lower, down
                                      # to tracker.hand_score_threshold, for the hand-conditioned boxes)
    nms_iou: float = 0.45             # detector NMS overlap (YOLOX's own default)
    detect_every: int = 2             # run the object detector on every N-th frame
    hand_every: int = 1               # run the hand model on every N-th frame (gaps interpolated)
    hand_input_width: int | None = None  # downscale frames to this width for the hand model
    mirrored: bool = False            # the video is mirrored (selfie camera)
    class_filter: str = "ontology"    # keep classes the ontology knows (+ dining table) | all
    require_hands: bool = True        # no hand in any frame is an error
    threads: int | None = None        # detector's onnxruntime intra-op threads (default: half the cores, 1-2)
    tracker: TrackerConfig = field(default_factory=lambda: TrackerConfig(max_gap=8, smooth=3))
    hand_sides: HandSideConfig = field(default_factory=HandSideConfig)
    #: class-agnostic discovery of handled objects (:mod:`pbd_bt.observe.discovery`); off: only
    #: the detector's classes make tracks
    discover: bool = True
    #: discovery settings; ``discovery.localizer`` None: the model cache's object_localizer when
    #: it is there (else the ``proposals`` source is left out, with a warning)
    discovery: DiscoveryConfig = field(default_factory=DiscoveryConfig)

    def __post_init__(self) -> None:
        if self.pose not in POSE_MODES:
            raise ValueError(f"pose must be one of {POSE_MODES}, got {self.pose!r}")
        if self.class_filter not in CLASS_FILTERS:
            raise ValueError(f"class_filter must be one of {CLASS_FILTERS}, got {self.class_filter!r}")
        if self.lost_hands not in ("mediapipe-full", "off"):
            raise ValueError(f"lost_hands must be mediapipe-full or off, got {self.lost_hands!r}")
        if self.detect_every < 1 or self.hand_every < 1 or self.lost_hands_every < 1:
            raise ValueError("detect_every, hand_every and lost_hands_every must be >= 1")

    def with_(self, **changes: Any) -> "PerceptionConfig":
        return replace(self, **{k: v for k, v in changes.items() if v is not None})

    def to_meta(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = _plain(v)
        return out

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> "PerceptionConfig":
        d = dict(data)
        if isinstance(d.get("tracker"), Mapping):
            d["tracker"] = TrackerConfig(**d["tracker"])
        if isinstance(d.get("hand_sides"), Mapping):
            d["hand_sides"] = HandSideConfig(**d["hand_sides"])
        if isinstance(d.get("discovery"), Mapping):
            dd = dict(d["discovery"])
            if isinstance(dd.get("tracker"), Mapping):
                dd["tracker"] = TrackerConfig(**{k: tuple(tuple(x) for x in v) if k == "class_groups" else v
                                                 for k, v in dd["tracker"].items()})
            if isinstance(dd.get("relocation"), Mapping):
                dd["relocation"] = RelocationConfig(**dd["relocation"])
            for k in ("sources", "shadow_ratio"):
                if k in dd:
                    dd[k] = tuple(dd[k])
            d["discovery"] = DiscoveryConfig(**dd)
        return cls(**d)
