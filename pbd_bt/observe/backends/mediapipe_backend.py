"""Hands and body from mediapipe 0.10.21's bundled ``solutions`` models (run offline, CPU).

* :class:`MediaPipeHands` — the primary hand source: 21 landmarks per hand; the wrist is landmark
  0. Mediapipe's handedness label assumes a *mirrored* (selfie) image; for an ordinary camera
  (``mirrored=False``) its "Left" is the person's own right hand, so the label is flipped. (Checked
  on a frontal clip: the hand mediapipe calls "Left" is where the Pose model puts landmark 16,
  the right wrist, on the image's left side.)
* :class:`MediaPipePose` — secondary: BlazePose's 33 landmarks, wrists 15 (left) and 16 (right)
  are the person's own. Only ``model_complexity=1`` is bundled in the wheel; 0 and 2 would try to
  download a model at run time, so they are refused. :func:`blazepose_to_coco18` maps the 33
  points to the 18-keypoint (OpenPose COCO) convention, RWrist = 4, LWrist = 7.

Both take BGR frames (OpenCV) and return pixel coordinates of the frame given.
"""

from __future__ import annotations

import numpy as np

from pbd_bt.observe.tracker import HandCandidate
from pbd_bt.observe.backends import require

#: COCO-18 keypoint k <- BlazePose landmark(s) (a tuple is averaged: the neck is the shoulders' mid)
BLAZEPOSE_TO_COCO18: tuple[tuple[int, ...], ...] = (
    (0,), (11, 12), (12,), (14,), (16,), (11,), (13,), (15,), (24,), (26,), (28,), (23,), (25,), (27,),
    (5,), (2,), (8,), (7,),
)
POSE_LEFT_WRIST, POSE_RIGHT_WRIST = 15, 16


#: hand landmarks: index-finger and little-finger knuckles (MCP joints)
INDEX_MCP, PINKY_MCP = 5, 17


def hand_roll(landmarks: np.ndarray) -> float:
    """In-plane roll of a hand (deg, counter-clockwise with image up = +90): the angle of the
    axis from the index to the little-finger knuckle. ``landmarks``: (21, >=2) px."""
    v = np.asarray(landmarks, float)[INDEX_MCP, :2] - np.asarray(landmarks, float)[PINKY_MCP, :2]
    return float(np.degrees(np.arctan2(-v[1], v[0])))


def blazepose_to_coco18(landmarks: np.ndarray) -> np.ndarray:
    """(33, 3) ``[x, y, visibility]`` -> (18, 3) in the OpenPose COCO-18 order (RWrist = 4, LWrist = 7)."""
    lm = np.asarray(landmarks, float)
    out = np.zeros((18, 3))
    for k, src in enumerate(BLAZEPOSE_TO_COCO18):
        out[k, :2] = lm[list(src), :2].mean(0)
        out[k, 2] = lm[list(src), 2].min()
    return out


class MediaPipeHands:
    """Mediapipe Hands. ``model_complexity`` 0 (lite, faster) or 1 (full); ``static``: treat each
    frame alone (stills) instead of tracking through a video; ``input_width``: downscale frames to
    this width before the model (coordinates are returned in the original frame)."""

    def __init__(self, *, model_complexity: int = 0, max_hands: int = 2, static: bool = False,
                 min_detection_confidence: float = 0.5, min_tracking_confidence: float = 0.5,
                 mirrored: bool = False, input_width: int | None = None):
        mp = require("mediapipe")
        self.cv2 = require("cv2")
        if model_complexity not in (0, 1):
            raise ValueError("mediapipe Hands model_complexity must be 0 or 1 (both bundled)")
        self.name = f"mediapipe-hands(complexity={model_complexity})"
        self.mirrored = mirrored
        self.input_width = input_width
        self._hands = mp.solutions.hands.Hands(
            static_image_mode=static, max_num_hands=max_hands, model_complexity=model_complexity,
            min_detection_confidence=min_detection_confidence, min_tracking_confidence=min_tracking_confidence)

    def landmarks(self, frame_bgr: np.ndarray) -> list[tuple[np.ndarray, str, float]]:
        """Per hand: (21, 3) landmarks ``[x px, y px, z (relative)]``, mediapipe's raw label
        ("Left"/"Right", mirrored convention) and its score."""
        H, W = frame_bgr.shape[:2]
        img = frame_bgr
        if self.input_width and W > self.input_width:
            h = int(round(H * self.input_width / W))
            img = self.cv2.resize(frame_bgr, (self.input_width, h), interpolation=self.cv2.INTER_AREA)
        res = self._hands.process(self.cv2.cvtColor(img, self.cv2.COLOR_BGR2RGB))
        out = []
        if not res.multi_hand_landmarks:
            return out
        for lms, hd in zip(res.multi_hand_landmarks, res.multi_handedness or []):
            pts = np.array([[p.x * W, p.y * H, p.z] for p in lms.landmark])
            c = hd.classification[0]
            out.append((pts, c.label, float(c.score)))
        return out

    def process(self, frame_bgr: np.ndarray) -> list[HandCandidate]:
        out = []
        for pts, label, score in self.landmarks(frame_bgr):
            # mediapipe's label is for a mirrored image: on an unmirrored camera "Left" is the
            # person's right hand.
            says_right = (label == "Right") if self.mirrored else (label == "Left")
            right = score if says_right else 1.0 - score
            box = np.concatenate([pts[:, :2].min(0), pts[:, :2].max(0)])
            out.append(HandCandidate(pts[0, :2].copy(), right, score, box, "mediapipe-hands", hand_roll(pts),
                                     landmarks=pts[:, :2].copy()))
        return out

    def close(self) -> None:
        self._hands.close()


class MediaPipePose:
    """Mediapipe Pose (BlazePose full, ``model_complexity=1``, the only bundled one)."""

    def __init__(self, *, static: bool = False, min_visibility: float = 0.5,
                 min_detection_confidence: float = 0.5, min_tracking_confidence: float = 0.5,
                 model_complexity: int = 1):
        mp = require("mediapipe")
        self.cv2 = require("cv2")
        if model_complexity != 1:
            # 0 (lite) and 2 (heavy) are not in the wheel: mediapipe would download them at run time.
            raise ValueError("only Pose model_complexity=1 is bundled with mediapipe 0.10.21 (0 and 2 "
                             "would be downloaded at run time)")
        self.name = "mediapipe-pose(complexity=1)"
        self.min_visibility = min_visibility
        self._pose = mp.solutions.pose.Pose(static_image_mode=static, model_complexity=1,
                                            min_detection_confidence=min_detection_confidence,
                                            min_tracking_confidence=min_tracking_confidence)

    def landmarks(self, frame_bgr: np.ndarray) -> np.ndarray | None:
        """(33, 3) ``[x px, y px, visibility]`` or None when no body was found."""
        H, W = frame_bgr.shape[:2]
        res = self._pose.process(self.cv2.cvtColor(frame_bgr, self.cv2.COLOR_BGR2RGB))
        if res.pose_landmarks is None:
            return None
        return np.array([[p.x * W, p.y * H, p.visibility] for p in res.pose_landmarks.landmark])

    def keypoints18(self, frame_bgr: np.ndarray) -> np.ndarray | None:
        lm = self.landmarks(frame_bgr)
        return None if lm is None else blazepose_to_coco18(lm)

    def process(self, frame_bgr: np.ndarray) -> list[HandCandidate]:
        """Both wrists whose visibility is at least ``min_visibility``; sides are the person's own."""
        lm = self.landmarks(frame_bgr)
        if lm is None:
            return []
        H, W = frame_bgr.shape[:2]
        out = []
        for idx, right in ((POSE_RIGHT_WRIST, 1.0), (POSE_LEFT_WRIST, 0.0)):
            x, y, v = lm[idx]
            if v >= self.min_visibility and 0 <= x < W and 0 <= y < H:
                out.append(HandCandidate(np.array([x, y]), right, float(v), None, "mediapipe-pose"))
        return out

    def close(self) -> None:
        self._pose.close()
