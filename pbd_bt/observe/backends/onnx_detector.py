"""YOLO-family object detectors exported to ONNX, run with onnxruntime on CPU.

Output layouts (``layout=``; ``"auto"`` detects it from the output shape for the model's input
size, with strides 8/16/32 giving ``cells = (H/8)(W/8) + (H/16)(W/16) + (H/32)(W/32)`` points):

=========== ====================== ==========================================================
layout      output                 meaning
=========== ====================== ==========================================================
``yolox``   [1, cells, 5 + C]      raw YOLOX head: cx, cy offsets in grid cells, log w, log h,
                                   objectness, C class scores; decoded here (grid + stride);
                                   an export made with ``decode_in_inference`` (values already
                                   in pixels) is recognised and not decoded twice
``yolov5``  [1, 3 * cells, 5 + C]  decoded cx, cy, w, h in input pixels, objectness, C classes
``yolov8``  [1, 4 + C, cells]      decoded cx, cy, w, h in input pixels, C classes (no
                                   objectness; also YOLOv9/v11 and other ultralytics exports)
``end2end`` [1, K, 6]              x0, y0, x1, y1, score, class id (NMS inside the model)
=========== ====================== ==========================================================

Score = objectness x class score (yolox, yolov5) or the class score (yolov8); then class-aware NMS
(``cv2.dnn.NMSBoxesBatched``). Pre-processing follows each family's own export: YOLOX takes BGR
0-255 letterboxed into the top-left corner (pad 114); the ultralytics families take RGB 0-1
letterboxed in the centre (pad 114). Class names: a class file (``classes=``), else the model's
``names`` metadata (ultralytics), else the 80 COCO names when the model has 80 classes.
"""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from pbd_bt.errors import InputError
from pbd_bt.observe.detections import COCO80, check_class_count, load_class_names
from pbd_bt.observe.tracker import Detections, nms
from pbd_bt.observe.backends import ort_options, require

LAYOUTS = ("auto", "yolox", "yolov5", "yolov8", "end2end")
STRIDES = (8, 16, 32)
PAD_VALUE = 114


def grid_cells(h: int, w: int, strides: tuple[int, ...] = STRIDES) -> int:
    return sum((h // s) * (w // s) for s in strides)


def detect_layout(shape: tuple[int, ...], input_hw: tuple[int, int]) -> tuple[str, int]:
    """(layout, number of classes) from an output shape, or ValueError."""
    if len(shape) == 3 and shape[0] == 1:
        a, b = int(shape[1]), int(shape[2])
    elif len(shape) == 2:
        a, b = int(shape[0]), int(shape[1])
    else:
        raise ValueError(f"output shape {list(shape)}")
    cells = grid_cells(*input_hw)
    if b == cells and 5 <= a < b:
        return "yolov8", a - 4
    if a == cells and b >= 6:
        return "yolox", b - 5
    if a == 3 * cells and b >= 6:
        return "yolov5", b - 5
    if b == 6:
        return "end2end", 0
    raise ValueError(f"output shape {list(shape)}")


def letterbox(img: np.ndarray, size_hw: tuple[int, int], centre: bool) -> tuple[np.ndarray, float, tuple[float, float]]:
    """Resize keeping the aspect ratio and pad with 114 to ``size_hw``: (image, scale, (dx, dy))."""
    import cv2

    H, W = size_hw
    h, w = img.shape[:2]
    r = min(H / h, W / w)
    nh, nw = int(round(h * r)), int(round(w * r))
    resized = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_LINEAR) if (nh, nw) != (h, w) else img
    out = np.full((H, W, 3), PAD_VALUE, dtype=np.uint8)
    dx = (W - nw) // 2 if centre else 0
    dy = (H - nh) // 2 if centre else 0
    out[dy:dy + nh, dx:dx + nw] = resized
    return out, r, (float(dx), float(dy))


class OnnxDetector:
    """An ONNX YOLO-family detector. ``detect(frame_bgr) -> Detections`` in frame pixels."""

    def __init__(self, model: str | Path, *, classes: str | Path | Mapping[int, str] | None = None,
                 layout: str = "auto", conf: float = 0.3, nms_iou: float = 0.45,
                 input_size: tuple[int, int] | None = None, threads: int | None = None):
        ort = require("onnxruntime")
        require("cv2")
        self.path = Path(model)
        if layout not in LAYOUTS:
            raise InputError(f"unknown detector layout {layout!r}", expected=" | ".join(LAYOUTS))
        if not self.path.is_file():
            raise InputError("detector model not found", path=str(self.path), expected="an ONNX model file")
        so = ort_options(threads)
        try:
            self.session = ort.InferenceSession(str(self.path), so, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own Fail/InvalidGraph/... types
            raise InputError(f"not a loadable ONNX model ({type(exc).__name__}: {str(exc).splitlines()[0][:200]})",
                             path=str(self.path), expected="an ONNX detector exported from YOLOX or YOLOv5/v8") from None
        inputs = self.session.get_inputs()
        if len(inputs) != 1 or len(inputs[0].shape) != 4:
            raise InputError(f"model inputs {[(i.name, i.shape) for i in inputs]}", path=str(self.path),
                             expected="one image input [1, 3, H, W]")
        self.input_name = inputs[0].name
        shp = inputs[0].shape
        if isinstance(shp[1], int) and shp[1] != 3:
            raise InputError(f"model input {self.input_name} has shape {shp}", path=str(self.path),
                             expected="[1, 3, H, W] (3 colour channels first)")
        if isinstance(shp[2], int) and isinstance(shp[3], int):
            self.input_hw = (shp[2], shp[3])
        else:
            self.input_hw = tuple(input_size) if input_size else (640, 640)  # type: ignore[assignment]
        meta = self.session.get_modelmeta().custom_metadata_map or {}
        out = self.session.get_outputs()
        probe = self.session.run(None, {self.input_name: np.zeros((1, 3, *self.input_hw), np.float32)})[0]
        self.output_shape = tuple(int(x) for x in probe.shape)
        try:
            auto_layout, n_cls = detect_layout(self.output_shape, self.input_hw)
        except ValueError:
            auto_layout, n_cls = None, None
        if layout == "auto":
            if auto_layout is None:
                raise InputError(
                    f"unexpected output shape {list(self.output_shape)} (output {out[0].name!r}) for input "
                    f"{[1, 3, *self.input_hw]}", path=str(self.path),
                    expected=f"[1, {grid_cells(*self.input_hw)}, 5+C] (YOLOX), [1, {3 * grid_cells(*self.input_hw)}, "
                             f"5+C] (YOLOv5), [1, 4+C, {grid_cells(*self.input_hw)}] (YOLOv8) or [1, K, 6] "
                             "(end2end); or --detector-layout")
            layout = auto_layout
        elif layout != auto_layout:
            ok = {"yolox": lambda s: s[-2] == grid_cells(*self.input_hw),
                  "yolov5": lambda s: s[-1] >= 6,
                  "yolov8": lambda s: s[-2] >= 5,
                  "end2end": lambda s: s[-1] == 6}[layout]
            if len(self.output_shape) not in (2, 3) or not ok(self.output_shape):
                raise InputError(f"output shape {list(self.output_shape)} does not fit layout {layout!r}",
                                 path=str(self.path), expected="a layout matching the model (or --detector-layout auto)")
            n_cls = {"yolox": self.output_shape[-1] - 5, "yolov5": self.output_shape[-1] - 5,
                     "yolov8": self.output_shape[-2] - 4, "end2end": 0}[layout]
        self.layout = layout
        self.centre_pad = layout != "yolox"
        self.rgb = layout != "yolox"
        self.scale01 = layout != "yolox"
        self._decoded: bool | None = None if layout == "yolox" else True
        self.conf, self.nms_iou = conf, nms_iou
        # class names
        names_path = None
        if classes is not None:
            if isinstance(classes, Mapping):
                names = dict(classes)
            else:
                names_path = str(classes)
                names = load_class_names(classes)
        elif "names" in meta:
            try:
                names = {int(k): str(v) for k, v in ast.literal_eval(meta["names"]).items()}
            except (ValueError, SyntaxError, AttributeError):
                raise InputError("model metadata 'names' is not a {id: name} dict", path=str(self.path),
                                 expected="--classes FILE") from None
        elif n_cls == 80 or (layout == "end2end"):
            names = dict(enumerate(COCO80))
        else:
            raise InputError(f"the model outputs {n_cls} classes and carries no class names", path=str(self.path),
                             expected=f"--classes FILE with {n_cls} names")
        if layout != "end2end":
            check_class_count(names, int(n_cls), names_path=names_path, model_path=str(self.path))
        self.n_classes = int(n_cls) if layout != "end2end" else len(names)
        self.names = names
        self.name = f"onnx:{self.path.name}({layout}, {self.input_hw[1]}x{self.input_hw[0]})"
        self._grid: tuple[np.ndarray, np.ndarray] | None = None

    # -- inference ----------------------------------------------------------------------------
    def preprocess(self, frame_bgr: np.ndarray) -> tuple[np.ndarray, float, tuple[float, float]]:
        import cv2

        img, r, pad = letterbox(frame_bgr, self.input_hw, centre=self.centre_pad)
        if self.rgb:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        x = img.transpose(2, 0, 1)[None].astype(np.float32)
        if self.scale01:
            x /= 255.0
        return np.ascontiguousarray(x), r, pad

    def raw(self, frame_bgr: np.ndarray) -> tuple[np.ndarray, float, tuple[float, float]]:
        x, r, pad = self.preprocess(frame_bgr)
        return self.session.run(None, {self.input_name: x})[0], r, pad

    def _yolox_grid(self) -> tuple[np.ndarray, np.ndarray]:
        if self._grid is None:
            H, W = self.input_hw
            grids, strides = [], []
            for s in STRIDES:
                hs, ws = H // s, W // s
                xv, yv = np.meshgrid(np.arange(ws), np.arange(hs))
                grids.append(np.stack((xv, yv), 2).reshape(-1, 2))
                strides.append(np.full((hs * ws, 1), s))
            self._grid = (np.concatenate(grids).astype(np.float32), np.concatenate(strides).astype(np.float32))
        return self._grid

    def decode(self, out: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Raw output -> (boxes (N, 4) xyxy in model-input px, scores (N,), class ids (N,))."""
        o = out[0] if out.ndim == 3 else out
        if self.layout == "end2end":
            keep = o[:, 4] >= self.conf
            return o[keep, :4].astype(float), o[keep, 4].astype(float), o[keep, 5].astype(int)
        if self.layout == "yolov8":
            o = o.T
            cls = o[:, 4:]
            ids = cls.argmax(1)
            scores = cls[np.arange(len(o)), ids]
        else:
            if self.layout == "yolox":
                if self._decoded is None:
                    # a decode_in_inference export has w, h in px; a raw one has log w, log h (< ~8)
                    self._decoded = bool(np.percentile(o[:, 2:4], 99) > 20)
                if not self._decoded:
                    grid, stride = self._yolox_grid()
                    o = o.copy()
                    o[:, :2] = (o[:, :2] + grid) * stride
                    o[:, 2:4] = np.exp(np.clip(o[:, 2:4], None, 20)) * stride
            cls = o[:, 5:]
            ids = cls.argmax(1)
            scores = o[:, 4] * cls[np.arange(len(o)), ids]
        keep = scores >= self.conf
        o, ids, scores = o[keep], ids[keep], scores[keep]
        boxes = np.column_stack([o[:, 0] - o[:, 2] / 2, o[:, 1] - o[:, 3] / 2,
                                 o[:, 0] + o[:, 2] / 2, o[:, 1] + o[:, 3] / 2]).astype(float)
        return boxes, scores.astype(float), ids.astype(int)

    def detect(self, frame_bgr: np.ndarray) -> Detections:
        out, r, (dx, dy) = self.raw(frame_bgr)
        boxes, scores, ids = self.decode(out)
        if len(boxes) == 0:
            return Detections.empty()
        keep = nms(boxes, scores, ids.tolist(), self.nms_iou, self.conf)
        boxes, scores, ids = boxes[keep], scores[keep], ids[keep]
        h, w = frame_bgr.shape[:2]
        boxes = (boxes - np.array([dx, dy, dx, dy])) / r
        boxes[:, [0, 2]] = np.clip(boxes[:, [0, 2]], 0, w)
        boxes[:, [1, 3]] = np.clip(boxes[:, [1, 3]], 0, h)
        ok = (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
        labels = tuple(self.names.get(int(i), f"class_{int(i)}") for i in ids[ok])
        return Detections(boxes[ok], scores[ok], labels)

    def close(self) -> None:
        pass

    def describe(self) -> dict[str, Any]:
        return {"model": str(self.path), "layout": self.layout, "input": list(self.input_hw),
                "classes": self.n_classes, "conf": self.conf, "nms_iou": self.nms_iou}
