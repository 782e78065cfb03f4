"""Class-agnostic object proposals: Google's Mobile Object Localizer v1 (an SSD on MobileNetV2 that
boxes any salient object, one class) exported to ONNX, run with onnxruntime on CPU.

Input: ``[1, 192, 192, 3]`` uint8 RGB, a plain resize (no letterbox, no normalisation). Outputs
(post-processed inside the graph): boxes ``[1, 100, 4]`` as ``y1, x1, y2, x2`` in 0-1, classes
(all 0), scores ``[1, 100]`` and a count. :class:`ObjectLocalizer` runs it on a *crop* (for
discovery: a square about 2.5x a holding hand's size, centred on the hand) and returns the boxes
in the frame's pixels. About 7 ms per call on one core (spin-waiting off), so discovery calls it
only near hands and only every few frames.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pbd_bt.errors import InputError
from pbd_bt.observe.backends import ort_options, require

INPUT_SIZE = 192


class ObjectLocalizer:
    """``propose(frame_bgr, crop) -> (boxes (N, 4) xyxy frame px, scores (N,))``, best first.

    ``crop``: ``[x0, y0, x1, y1]`` px (clipped to the frame); ``min_score``: boxes below are dropped.
    """

    def __init__(self, model: str | Path, *, min_score: float = 0.1, threads: int | None = None):
        ort = require("onnxruntime")
        self.cv2 = require("cv2")
        self.path = Path(model)
        if not self.path.is_file():
            raise InputError("object localizer model not found", path=str(self.path),
                             expected="mobile_object_localizer_v1_192.onnx (see the models README)")
        # one thread by default: a 192 px input gains little from a second one, and discovery runs
        # it on the main thread while the detector works in its own
        opts = ort_options(threads or 1)
        try:
            self.session = ort.InferenceSession(str(self.path), sess_options=opts,
                                                providers=["CPUExecutionProvider"])
        except Exception as exc:  # corrupt file, wrong format
            raise InputError(f"onnxruntime cannot load the model ({type(exc).__name__}: {exc})",
                             path=str(self.path), expected="an ONNX model") from None
        inp = self.session.get_inputs()[0]
        if list(inp.shape[1:]) != [INPUT_SIZE, INPUT_SIZE, 3]:
            raise InputError(f"model input {inp.shape} is not [1, 192, 192, 3]", path=str(self.path),
                             expected="Mobile Object Localizer v1 (192x192 RGB uint8)")
        self.input_name = inp.name
        outs = [o.name for o in self.session.get_outputs()]
        # boxes, classes, scores, count in graph order
        self.out_names = [outs[0], outs[2]]
        self.min_score = min_score
        self.name = f"localizer:{self.path.name}"

    def propose(self, frame_bgr: np.ndarray, crop: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        H, W = frame_bgr.shape[:2]
        if crop is None:
            x0, y0, x1, y1 = 0, 0, W, H
        else:
            x0, y0 = int(max(0, np.floor(crop[0]))), int(max(0, np.floor(crop[1])))
            x1, y1 = int(min(W, np.ceil(crop[2]))), int(min(H, np.ceil(crop[3])))
        if x1 - x0 < 8 or y1 - y0 < 8:
            return np.zeros((0, 4)), np.zeros(0)
        img = self.cv2.resize(frame_bgr[y0:y1, x0:x1], (INPUT_SIZE, INPUT_SIZE), interpolation=self.cv2.INTER_AREA)
        img = self.cv2.cvtColor(img, self.cv2.COLOR_BGR2RGB)[None]
        boxes, scores = self.session.run(self.out_names, {self.input_name: img})
        boxes = np.asarray(boxes, float).reshape(-1, 4)
        scores = np.asarray(scores, float).reshape(-1)
        keep = scores >= self.min_score
        boxes, scores = boxes[keep], scores[keep]
        cw, ch = x1 - x0, y1 - y0
        out = np.column_stack([x0 + boxes[:, 1] * cw, y0 + boxes[:, 0] * ch,
                               x0 + boxes[:, 3] * cw, y0 + boxes[:, 2] * ch]) if len(boxes) else np.zeros((0, 4))
        order = np.argsort(-scores, kind="stable")
        return out[order], scores[order]

    def close(self) -> None:
        self.session = None
