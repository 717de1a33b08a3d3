"""The YOLO semantic filter at run time: an exported YOLOv8 ONNX model under onnxruntime.

This is the only module that imports onnxruntime; no torch or ultralytics is needed here.
Pre- and post-processing follow ultralytics' own, so boxes agree with ``YOLO.predict``:

1. letterbox: resize keeping the aspect ratio, pad with grey 114 to ``imgsz x imgsz``, centred;
2. the network gives ``(1, 4 + C, N)``: per anchor ``cx, cy, w, h`` (letterboxed pixels) then
   C class scores (already sigmoid-ed);
3. keep anchors whose best score reaches ``conf``, class-wise NMS at ``iou``, undo the letterbox.

Keypoints inside the boxes of the chosen classes are dropped (paper classes 1..C, where the
YOLO id is the paper class minus one: GGCM-E class 0 is never a box).
"""

from __future__ import annotations

import ast
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

# onnxruntime phones home unless told not to, and must be told before it is first imported.
os.environ.setdefault("ORT_DISABLE_TELEMETRY", "1")
import onnxruntime as ort

from .yolo_dataset import square_tiles  # the training set's tiling, to cut frames the same way
from .yolo_regions import KeypointScore

log = logging.getLogger(__name__)

MODEL_NAME = "ggcm_yolov8n_192.onnx"
_PACKAGE_DIR = Path(__file__).resolve().parent  # semantic_filter/


def shipped_model(package_dir: Path = _PACKAGE_DIR) -> Path:
    """The model of the repository's ``data/models/`` (its card: MODEL_CARD.md beside it).

    A wheel carries it inside this package (``semantic_filter/_data/models``, see setup.py); a
    checkout, plain or editable, has it beside the package. The installed path if it exists,
    else the checkout's (which :func:`load_model`'s error then names).

    Args:
        package_dir: the ``semantic_filter`` package folder (a test gives another layout).
    """
    installed = package_dir / "_data" / "models" / MODEL_NAME
    return installed if installed.is_file() else package_dir.parent / "data" / "models" / MODEL_NAME


#: The model shipped with the package.
DEFAULT_MODEL = shipped_model()
PAD_VALUE = 114  # ultralytics' letterbox grey
MAX_WH = 7680  # ultralytics' class offset for class-wise NMS in one pass
MAX_DET = 300
STRIDE = 32  # YOLOv8's largest stride: a dynamic input's sides must be multiples of it


class ModelLoadError(ValueError):
    """The ONNX model is missing, corrupt, or does not fit what the filter was asked for."""


@dataclass(frozen=True)
class Detections:
    """Boxes found in one image, in that image's pixels.

    Attributes:
        xyxy: (M, 4) float32 ``x1, y1, x2, y2`` pixels, clipped to the image.
        conf: (M,) float32 best class score.
        cls: (M,) int64 YOLO class id 0..C-1 (paper class = id + 1).
    """

    xyxy: np.ndarray
    conf: np.ndarray
    cls: np.ndarray

    def __len__(self) -> int:
        return len(self.cls)


def letterbox(
    image: np.ndarray, imgsz: int | tuple[int, int]
) -> tuple[np.ndarray, tuple[float, float], tuple[int, int]]:
    """Resize keeping aspect and pad to the network input, the way ultralytics' ``LetterBox`` does.

    Args:
        image: (H, W) uint8 gray or (H, W, 3) uint8 BGR.
        imgsz: side of the square network input, or its ``(height, width)``, pixels.

    Returns:
        (h, w, 3) uint8 BGR at the input's size; the scales ``(gain_x, gain_y)`` (input px per
        image px, per axis, because each resized side is rounded to whole pixels: ultralytics'
        ``scale_boxes`` undoes them separately); the ``(left, top)`` padding in input pixels.
    """
    out_h, out_w = (imgsz, imgsz) if isinstance(imgsz, int) else imgsz
    if image.ndim == 2:
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)  # training images were gray PNGs read as BGR
    h, w = image.shape[:2]
    gain = min(out_h / h, out_w / w)
    new_w, new_h = max(int(round(w * gain)), 1), max(int(round(h * gain)), 1)
    dw, dh = (out_w - new_w) / 2, (out_h - new_h) / 2
    if (new_w, new_h) != (w, h):
        image = cv2.resize(image, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
    # The -0.1/+0.1 split an odd padding the same way ultralytics does (one more pixel at the end).
    top, bottom = int(round(dh - 0.1)), int(round(dh + 0.1))
    left, right = int(round(dw - 0.1)), int(round(dw + 0.1))
    out = cv2.copyMakeBorder(
        image, top, bottom, left, right, cv2.BORDER_CONSTANT, value=(PAD_VALUE,) * 3
    )
    return out, (new_w / w, new_h / h), (left, top)


def strip_size(height: int, width: int, side: int) -> tuple[int, int]:
    """The input ``(h, w)`` that shows a whole frame at the scale of its tiles: the short side
    becomes ``side``, the long one the next multiple of the network's stride (32)."""
    scale = side / min(height, width)
    def up(x: int) -> int:
        return int(np.ceil(x * scale / STRIDE) * STRIDE)

    return (side, up(width)) if width >= height else (up(height), side)


def to_blob(letterboxed: np.ndarray) -> np.ndarray:
    """(S, S, 3) uint8 BGR -> (1, 3, S, S) float32 RGB in [0, 1], the network's input."""
    rgb = letterboxed[:, :, ::-1].transpose(2, 0, 1)
    return np.ascontiguousarray(rgb, dtype=np.float32)[None] / 255.0


def nms(boxes: np.ndarray, scores: np.ndarray, iou: float) -> np.ndarray:
    """Greedy non-maximum suppression (as torchvision's ``nms``).

    Args:
        boxes: (M, 4) float ``x1, y1, x2, y2``.
        scores: (M,) float.
        iou: a box is suppressed when its IoU with a kept, higher-scoring box exceeds this.

    Returns:
        Indices of the kept boxes, highest score first.
    """
    order = np.argsort(-scores, kind="stable")
    x1, y1, x2, y2 = (boxes[:, i] for i in range(4))
    areas = (x2 - x1) * (y2 - y1)
    keep: list[int] = []
    while order.size:
        i = order[0]
        keep.append(int(i))
        rest = order[1:]
        iw = np.clip(np.minimum(x2[i], x2[rest]) - np.maximum(x1[i], x1[rest]), 0, None)
        ih = np.clip(np.minimum(y2[i], y2[rest]) - np.maximum(y1[i], y1[rest]), 0, None)
        inter = iw * ih
        overlap = inter / (areas[i] + areas[rest] - inter + 1e-9)
        order = rest[overlap <= iou]
    return np.asarray(keep, dtype=np.int64)


def decode(
    output: np.ndarray,
    gain: tuple[float, float],
    pad: tuple[int, int],
    shape: tuple[int, int],
    conf: float = 0.25,
    iou: float = 0.7,
) -> Detections:
    """Turn the raw ``(1, 4 + C, N)`` network output into boxes in image pixels.

    Args:
        output: (1, 4 + C, N) float32 raw model output.
        gain, pad: from :func:`letterbox`.
        shape: (H, W) of the original image, to clip to.
        conf: minimum best-class score of a box.
        iou: NMS overlap threshold (ultralytics' default 0.7).
    """
    pred = output[0].T  # (N, 4 + C)
    scores = pred[:, 4:]
    cls = scores.argmax(axis=1)
    best = scores[np.arange(len(pred)), cls]
    sel = best > conf  # ultralytics keeps scores strictly above the threshold
    xywh, best, cls = pred[sel, :4], best[sel], cls[sel]
    xyxy = np.concatenate([xywh[:, :2] - xywh[:, 2:] / 2, xywh[:, :2] + xywh[:, 2:] / 2], axis=1)
    # One NMS for all classes: boxes of different classes are shifted apart so they never overlap.
    kept = nms(xyxy + cls[:, None] * MAX_WH, best, iou)[:MAX_DET]
    xyxy, best, cls = xyxy[kept], best[kept], cls[kept]
    xyxy = (xyxy - np.array([pad[0], pad[1], pad[0], pad[1]], np.float32)) / np.array(
        [gain[0], gain[1], gain[0], gain[1]], np.float32
    )
    h, w = shape
    xyxy[:, [0, 2]] = xyxy[:, [0, 2]].clip(0, w)
    xyxy[:, [1, 3]] = xyxy[:, [1, 3]].clip(0, h)
    return Detections(xyxy.astype(np.float32), best.astype(np.float32), cls.astype(np.int64))


@dataclass(frozen=True)
class ModelInfo:
    """What a model file says about itself (ONNX ``metadata_props`` and its input shape)."""

    path: Path
    imgsz: int
    names: dict[int, str]
    meta: dict[str, str]
    batched: bool = False  # a dynamic batch axis: a frame's tiles go through in one run
    dynamic_size: bool = False  # dynamic image axes: a whole frame can go through as a strip

    @property
    def nc(self) -> int:
        return len(self.names)

    @property
    def tiles(self) -> str:
        """How a frame is cut before detection: ``short_side`` (square tiles, as trained) or ``none``."""
        return self.meta.get("tiles", "none")


def _input_side(path: Path, shape: list, meta: dict[str, str]) -> tuple[int, bool, bool]:
    """``(side, batched, dynamic_size)`` of a Bx3xSxS input: B is 1 or dynamic; S is fixed, or dynamic and
    then read from the metadata's ``imgsz`` (ultralytics' ``dynamic=True`` frees all axes; a
    dynamic S is what :meth:`Detector.detect_strip` needs)."""
    if len(shape) != 4 or shape[1] != 3:
        raise ModelLoadError(f"{path}: expected a Bx3xSxS input, got {shape}")
    batch, h, w = shape[0], shape[2], shape[3]
    batched = not isinstance(batch, int)
    if not batched and batch != 1:
        raise ModelLoadError(f"{path}: expected a batch of 1 or a dynamic batch, got {shape}")
    if isinstance(h, int) and isinstance(w, int):
        if h != w:
            raise ModelLoadError(f"{path}: expected a square input, got {shape}")
        return h, batched, False
    try:
        sides = ast.literal_eval(meta.get("imgsz", ""))
        side = int(sides[0] if isinstance(sides, (list, tuple)) else sides)
    except (ValueError, SyntaxError, TypeError, IndexError):
        raise ModelLoadError(f"{path}: input {shape} is dynamic and metadata has no imgsz") from None
    return side, batched, True


def _read_info(path: Path, session: ort.InferenceSession) -> ModelInfo:
    """Check the input (1x3xSxS or Bx3xSxS) and that the metadata's class count fits the output."""
    meta = dict(session.get_modelmeta().custom_metadata_map)
    inp, out = session.get_inputs()[0], session.get_outputs()[0]
    side, batched, dynamic_size = _input_side(path, list(inp.shape), meta)
    if "names" not in meta:
        raise ModelLoadError(f"{path}: metadata has no 'names'; export it with semantic_filter export")
    try:
        names = {int(k): str(v) for k, v in ast.literal_eval(meta["names"]).items()}
    except (ValueError, SyntaxError, AttributeError):
        raise ModelLoadError(f"{path}: metadata 'names' is not a dict: {meta['names']!r}") from None
    if "nc" in meta and int(meta["nc"]) != len(names):
        raise ModelLoadError(f"{path}: metadata nc={meta['nc']} but {len(names)} names")
    channels = out.shape[1] if len(out.shape) == 3 else None
    if channels != 4 + len(names):
        raise ModelLoadError(
            f"{path}: output {out.shape} does not fit {len(names)} classes (expected (B, "
            f"{4 + len(names)}, N))"
        )
    return ModelInfo(path=path, imgsz=side, names=names, meta=meta, batched=batched,
                     dynamic_size=dynamic_size)


def load_model(path: str | Path, threads: int = 2) -> tuple[ort.InferenceSession, ModelInfo]:
    """Open an ONNX detector on the CPU, or raise :class:`ModelLoadError` naming the file.

    Args:
        path: the ``.onnx`` file.
        threads: onnxruntime intra-op threads.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelLoadError(
            f"model {path} not found; pass model=PATH (an ONNX file from `python -m "
            f"semantic_filter export`) or restore the shipped {DEFAULT_MODEL}"
        )
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.log_severity_level = 3
    try:
        session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own untyped errors for a bad file
        raise ModelLoadError(f"{path}: not a loadable ONNX model ({exc})") from None
    return session, _read_info(path, session)


class Detector:
    """An ONNX YOLOv8 detector: image in, :class:`Detections` out."""

    def __init__(
        self, path: str | Path, threads: int = 2, conf: float = 0.25, iou: float = 0.7,
        whole: bool = False,
    ):
        self.session, self.info = load_model(path, threads)
        self.conf, self.iou = conf, iou
        self.whole = whole
        if whole and not self.info.dynamic_size:
            raise ModelLoadError(f"{self.info.path}: whole=1 needs dynamic image axes; the input "
                                 f"is fixed at {self.info.imgsz} px (export it again)")
        self._input = self.session.get_inputs()[0].name

    def __call__(self, image: np.ndarray) -> Detections:
        """Detect in one (H, W) gray or (H, W, 3) BGR uint8 image."""
        return self.detect_many([image])[0]

    def detect_many(
        self, images: list[np.ndarray], size: int | tuple[int, int] | None = None
    ) -> list[Detections]:
        """Detect in several images: one network run for all where the model takes a batch.

        ``size``: the network input they are letterboxed to (default the model's square side).
        """
        boxed = [letterbox(image, size or self.info.imgsz) for image in images]
        blobs = [to_blob(b) for b, _, _ in boxed]
        if self.info.batched:
            (outputs,) = self.session.run(None, {self._input: np.concatenate(blobs)})
        else:
            outputs = [self.session.run(None, {self._input: blob})[0][0] for blob in blobs]
        return [
            decode(output[None], gain, pad, image.shape[:2], self.conf, self.iou)
            for output, (_, gain, pad), image in zip(outputs, boxed, images)
        ]

    def detect_frame(self, image: np.ndarray) -> Detections:
        """Detect in a whole frame, cut into the tiles the model was trained on (if any).

        A model trained on square tiles of the short side (metadata ``tiles=short_side``) sees
        each tile on its own (4 tiles for a 1226 x 370 KITTI frame, one batch where the model
        has a dynamic batch axis); the boxes are shifted back into frame pixels and pooled.
        Boxes are not merged across tiles: where tiles overlap, one patch may be found twice,
        which changes no keypoint mask.
        """
        if self.info.tiles == "none":
            return self(image)
        if self.info.tiles != "short_side":
            raise ModelLoadError(f"{self.info.path}: metadata tiles={self.info.tiles!r}: "
                                 "expected 'none' or 'short_side'")
        if self.whole:
            return self.detect_strip(image)
        h, w = image.shape[:2]
        tiles = square_tiles(w, h)
        found = self.detect_many([image[y0 : y0 + s, x0 : x0 + s] for x0, y0, s in tiles])
        parts = [(det.xyxy + np.array([x0, y0, x0, y0], np.float32), det.conf, det.cls)
                 for det, (x0, y0, _) in zip(found, tiles)]
        return Detections(*(np.concatenate([p[k] for p in parts]) for k in range(3)))


    def detect_strip(self, image: np.ndarray) -> Detections:
        """Detect in a whole frame in one network run, at the scale of its tiles.

        A model with dynamic image axes sees the frame scaled so that its short side is the
        model's side, as each tile is (:func:`strip_size`: 192 x 640 for a KITTI frame at
        imgsz 192): the same scale, no overlapping tiles, 17 % fewer pixels than 4 tiles, and
        no tile borders inside the frame.
        """
        return self.detect_many([image], strip_size(*image.shape[:2], self.info.imgsz))[0]


def _parse_classes(text: str, nc: int) -> tuple[int, ...]:
    """``"5,6"`` (paper classes, 1-based) -> YOLO ids ``(4, 5)``, each checked against nc."""
    try:
        paper = [int(t) for t in text.replace("+", ",").split(",") if t.strip()]
    except ValueError:
        raise ValueError(f"classes={text!r}: expected paper classes like 6 or 5,6") from None
    bad = [c for c in paper if not 1 <= c <= nc]
    if bad or not paper:
        raise ValueError(f"classes={text!r}: each class must be in 1..{nc}")
    return tuple(sorted({c - 1 for c in paper}))


class YoloFilter:
    """Drop keypoints inside YOLO boxes of the chosen GGCM-E classes (the keypoint-filter hook).

    Args:
        model: path of the ONNX model; defaults to the shipped one.
        classes: paper classes (1..C) whose boxes drop keypoints; the paper's best filter
            drops class 6 (its "six-class filter", Tables 3-4).
        nc: the class count the model must have (its metadata is checked when it loads).
        conf, iou: detection score threshold and NMS overlap; ``conf=None`` takes the one the
            model's metadata names (its card's operating point), else 0.25.
        imgsz: the network input side the model must have; ``None`` takes the model's.
        threads: onnxruntime intra-op threads.
        every: run the detector on every k-th new image and reuse its mask in between.
        whole: run a tiled model once on the whole frame at the tiles' scale
            (:meth:`Detector.detect_strip`) instead of once per tile; needs dynamic image axes.
        score: also give every keypoint its direct GGCM-E class (the model's n, l, th) and
            report, per frame, how the drops agree with it (``stats()["keypoints"]``: tp, fp,
            fn, tn); the drops themselves do not change. About 4 ms per 2000 keypoints.
    """

    name = "yolo"

    def __init__(
        self,
        model: str | Path | None = None,
        classes: str | tuple[int, ...] = "6",
        nc: int = 6,
        conf: float | None = None,
        iou: float = 0.7,
        imgsz: int | None = None,
        threads: int = 2,
        every: int = 1,
        score: bool = False,
        whole: bool = False,
    ) -> None:
        path = Path(model) if model is not None else DEFAULT_MODEL
        if every < 1:
            raise ValueError(f"every={every}: expected an integer >= 1")
        if threads < 1:
            raise ValueError(f"threads={threads}: expected an integer >= 1")
        for key, value in (("conf", 0.0 if conf is None else conf), ("iou", iou)):
            if not 0.0 <= value <= 1.0:  # a score and an overlap: NaN fails this too
                raise ValueError(f"{key}={value}: expected a number in [0, 1]")
        self.detector = Detector(path, threads=threads, iou=iou, whole=whole)
        info = self.detector.info
        self.detector.conf = float(info.meta.get("conf", 0.25)) if conf is None else conf
        if info.nc != nc:
            raise ModelLoadError(f"{path}: model has {info.nc} classes {info.names}, expected {nc}")
        if imgsz is not None and imgsz != info.imgsz:
            raise ModelLoadError(f"{path}: model input is {info.imgsz} px, expected imgsz={imgsz}")
        self.drop_ids = _parse_classes(classes, nc) if isinstance(classes, str) else tuple(classes)
        self.every = every
        self._scorer = _direct_scorer(info, self.drop_ids) if score else None
        self._score: dict | None = None
        self._calls = 0
        self._last_image: np.ndarray | None = None
        self._mask: np.ndarray | None = None
        self._boxes: Detections | None = None
        self._dropped = 0

    @classmethod
    def from_args(cls, args: dict[str, str]) -> YoloFilter:
        """Build from ``--filter-arg key=value`` strings (keys: the constructor's arguments)."""
        allowed = {"model", "classes", "nc", "conf", "iou", "imgsz", "threads", "every", "score",
                   "whole"}
        unknown = sorted(set(args) - allowed)
        if unknown:
            raise ValueError(f"unknown yolo filter argument(s) {unknown}; allowed: {sorted(allowed)}")
        kw: dict[str, object] = {k: args[k] for k in ("model", "classes") if k in args}
        for key in ("nc", "imgsz", "threads", "every"):
            if key in args:
                kw[key] = int(args[key])
        for key in ("conf", "iou"):
            if key in args:
                kw[key] = float(args[key])
        for key in ("score", "whole"):
            if key in args:
                flag = str(args[key]).strip().lower()
                if flag not in ("0", "1", "true", "false"):
                    raise ValueError(f"{key}={args[key]!r}: expected 0, 1, true or false")
                kw[key] = flag in ("1", "true")
        return cls(**kw)  # type: ignore[arg-type]

    def _update(self, image: np.ndarray) -> np.ndarray:
        """The (H, W) uint8 mask of this image (0 inside dropped boxes), detecting if needed."""
        # keep() and detection_mask() on the same frame must not run the network twice.
        same = (
            self._last_image is not None
            and self._last_image.shape == image.shape
            and np.array_equal(self._last_image, image)
        )
        if same and self._mask is not None:
            return self._mask
        reuse = self._mask is not None and self._calls % self.every != 0
        self._calls += 1
        self._last_image = image.copy()
        if reuse and self._mask is not None and self._mask.shape == image.shape[:2]:
            return self._mask
        self._boxes = self.detector.detect_frame(image)
        mask = np.full(image.shape[:2], 255, dtype=np.uint8)
        for (x1, y1, x2, y2), c in zip(self._boxes.xyxy, self._boxes.cls):
            if c in self.drop_ids:
                mask[int(np.floor(y1)) : int(np.ceil(y2)), int(np.floor(x1)) : int(np.ceil(x2))] = 0
        self._mask = mask
        return mask

    def detection_mask(self, image: np.ndarray) -> np.ndarray:
        """(H, W) uint8: 0 inside boxes of the dropped classes, 255 elsewhere."""
        return self._update(image).copy()

    def keep(self, image: np.ndarray, points_xy: np.ndarray, sizes: np.ndarray) -> np.ndarray:
        """(N,) bool, False for keypoints (N, 2 pixels) inside a box of a dropped class."""
        mask = self._update(image)
        h, w = mask.shape
        xy = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
        x = np.clip(np.floor(xy[:, 0]).astype(np.int64), 0, w - 1)
        y = np.clip(np.floor(xy[:, 1]).astype(np.int64), 0, h - 1)
        kept = mask[y, x] > 0
        self._dropped = int((~kept).sum())
        if self._scorer is not None:
            target = ~self._scorer.keep(image, xy, sizes)  # the direct filter drops the targets
            score = KeypointScore.of(~kept, target)
            self._score = {"tp": score.tp, "fp": score.fp, "fn": score.fn, "tn": score.tn}
        return kept

    def stats(self) -> dict:
        """The last frame: boxes found, keypoints dropped and boxes per class name."""
        boxes = self._boxes
        names = self.detector.info.names
        counts = {names[i]: 0 for i in sorted(names)}
        if boxes is not None:
            for c in boxes.cls:
                counts[names[int(c)]] += 1
        out = {"boxes": len(boxes) if boxes else 0, "dropped": self._dropped, "class_counts": counts}
        if self._score is not None:
            out["keypoints"] = dict(self._score)
        return out


def _direct_scorer(info: ModelInfo, drop_ids: tuple[int, ...]):
    """The direct GGCM-E filter of the classes a model drops, with the model's n, l, th."""
    from .direct import GgcmFilter

    if info.meta.get("grouping", "eq11") != "eq11":
        raise ModelLoadError(f"{info.path}: score needs a model of Eq. 11 classes, "
                             f"not grouping={info.meta.get('grouping')!r}")
    meta = info.meta
    l, th, n = int(meta.get("l", 16)), float(meta.get("th", 0.25)), int(meta.get("n", 33))
    return GgcmFilter(classes=[i + 1 for i in drop_ids], l=l, th=th, n=n)
