"""Offline YOLOv8 training, validation and ONNX export (the optional ``train`` extra).

Nothing here is needed to run the filter: :mod:`semantic_filter.yolo_onnx` runs the exported
model with onnxruntime alone. This module imports ultralytics (and so torch) only inside its
functions, after :func:`offline_environment` has made sure ultralytics never reaches the network:

- ``YOLO_OFFLINE=1`` turns off its online checks, update checks and analytics;
- ``YOLO_CONFIG_DIR`` points into the run folder, where a local ``Arial.ttf`` (matplotlib's
  DejaVuSans, under ultralytics' font name) stops ``check_font`` from downloading one;
- the network is built from its yaml (no pre-trained ``.pt``), and ``amp=False`` skips the AMP
  check that would fetch ``yolo26n.pt``.

``tests/test_yolo_train.py`` proves it with an audit hook that records every socket connect.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

log = logging.getLogger(__name__)

INSTALL_HINT = (
    "training needs the optional extra: pip install -e '.[train]' "
    "(torch, ultralytics-opencv-headless, onnx, onnxslim)"
)


#: Detections kept per image in validation: a KITTI frame has ~800 patch boxes, ultralytics
#: keeps 300 by default, which would cap recall near 40%.
MAX_DET = 1000


class TrainingError(ValueError):
    """Training or export cannot start: the extra is missing, or an input file is wrong."""


def offline_environment(run_dir: str | Path) -> Path:
    """Make ultralytics work offline from ``run_dir``; call before it is first imported.

    Returns:
        The folder ultralytics reads (``$YOLO_CONFIG_DIR/Ultralytics``), holding ``Arial.ttf``.
    """
    if "ultralytics" in sys.modules and os.environ.get("YOLO_OFFLINE") != "1":
        log.warning("ultralytics was imported before YOLO_OFFLINE=1 was set; it may go online")
    config = Path(run_dir).resolve() / "ultralytics_config"
    config.mkdir(parents=True, exist_ok=True)
    os.environ["YOLO_OFFLINE"] = "1"
    os.environ.setdefault("YOLO_CONFIG_DIR", str(config))
    import matplotlib

    font = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
    # ultralytics reads its settings and fonts from YOLO_CONFIG_DIR/Ultralytics.
    target = Path(os.environ["YOLO_CONFIG_DIR"]) / "Ultralytics"
    target.mkdir(parents=True, exist_ok=True)
    for name in ("Arial.ttf", "Arial.Unicode.ttf"):
        if not (target / name).exists():
            shutil.copyfile(font, target / name)
    return target


def _yolo():
    try:
        from ultralytics import YOLO, settings
    except ImportError:
        raise TrainingError(INSTALL_HINT) from None
    settings.update({"sync": False})  # no analytics, even if YOLO_OFFLINE were unset later
    return YOLO


@dataclass(frozen=True)
class ClassMetrics:
    """Precision, recall and mAP@0.5 of one class (or ``all``), fractions in [0, 1]."""

    name: str
    instances: int
    precision: float
    recall: float
    map50: float


def metrics_table(validation) -> list[ClassMetrics]:
    """Per-class and overall rows from ultralytics' ``DetMetrics`` (the paper's Table 2)."""
    box = validation.box
    names = validation.names
    counts = getattr(validation, "nt_per_class", None)
    rows = [
        ClassMetrics("all", int(counts.sum()) if counts is not None else -1,
                     float(box.mp), float(box.mr), float(box.map50))
    ]
    for i, c in enumerate(box.ap_class_index):
        p, r, ap50, _ = box.class_result(i)
        n = int(counts[c]) if counts is not None else -1
        rows.append(ClassMetrics(names[int(c)], n, float(p), float(r), float(ap50)))
    return rows


def format_table(rows: list[ClassMetrics]) -> str:
    """A Markdown table of :class:`ClassMetrics` rows, percentages with one decimal."""
    lines = ["| class | instances | P % | R % | mAP@0.5 % |", "|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(
            f"| {r.name} | {r.instances} | {100 * r.precision:.1f} | {100 * r.recall:.1f} "
            f"| {100 * r.map50:.1f} |"
        )
    return "\n".join(lines)


def train(
    data: str | Path,
    model: str = "yolov8n.yaml",
    epochs: int = 50,
    imgsz: int = 320,
    device: str = "cpu",
    out: str | Path = "results/yolo_train",
    batch: int = 16,
    workers: int = 0,
    seed: int = 0,
    **overrides,
) -> dict:
    """Train a YOLOv8 detector from scratch, offline, and validate its best weights.

    Args:
        data: a dataset folder (holding ``data.yaml``) or the yaml itself.
        model: an ultralytics model yaml (``yolov8n.yaml``); a ``.pt`` only if it exists here.
        epochs, imgsz, batch, seed: as ultralytics takes them.
        device: ``cpu`` or a CUDA index such as ``0``.
        out: the run folder; weights land in ``out/train/weights/best.pt``.
        workers: dataloader workers (0 keeps everything in this process).
        **overrides: any other ultralytics train argument (``lr0``, ``mosaic``...).

    Returns:
        ``{"weights": path, "metrics": [ClassMetrics as dict...]}``, also written to
        ``out/metrics.json`` and ``out/metrics.md``.
    """
    data = Path(data)
    data_yaml = data / "data.yaml" if data.is_dir() else data
    if not data_yaml.is_file():
        raise TrainingError(f"{data_yaml} not found; build it with `python -m semantic_filter dataset`")
    if model.endswith(".pt") and not Path(model).is_file():
        raise TrainingError(f"weights {model} not found here (pre-trained weights are never downloaded)")
    out = Path(out).resolve()
    offline_environment(out)
    yolo = _yolo()(model)
    args = dict(data=str(data_yaml), epochs=epochs, imgsz=imgsz, device=device, batch=batch,
                workers=workers, seed=seed, project=str(out), name="train", exist_ok=True,
                amp=False, plots=False, pretrained=False, verbose=False, max_det=MAX_DET)
    args.update(overrides)
    yolo.train(**args)
    best = out / "train" / "weights" / "best.pt"
    rows = validate(best, data_yaml, imgsz=imgsz, device=device, out=out,
                    max_det=int(args.get("max_det", MAX_DET)))
    return {"weights": str(best), "metrics": [asdict(r) for r in rows]}


def validate(
    weights: str | Path, data: str | Path, imgsz: int = 320, device: str = "cpu",
    out: str | Path = "results/yolo_val", max_det: int = 1000,
) -> list[ClassMetrics]:
    """P/R/mAP@0.5 per class and overall on the validation split; writes ``out/metrics.*``.

    ``max_det`` is raised from ultralytics' 300 because a KITTI frame holds ~800 patches.
    """
    out = Path(out).resolve()
    offline_environment(out)
    yolo = _yolo()(str(weights))
    res = yolo.val(data=str(data), imgsz=imgsz, device=device, batch=16, workers=0,
                   plots=False, project=str(out), name="val", exist_ok=True, verbose=False,
                   max_det=max_det)
    rows = metrics_table(res)
    (out / "metrics.json").write_text(json.dumps([asdict(r) for r in rows], indent=2))
    (out / "metrics.md").write_text(format_table(rows) + "\n")
    log.info("validation of %s:\n%s", weights, format_table(rows))
    return rows


def export_onnx(
    weights: str | Path, out: str | Path, imgsz: int = 320, opset: int = 12,
    extra_meta: dict[str, str] | None = None,
) -> Path:
    """Export trained weights to a static 1x3xSxS ONNX model with our metadata added.

    ultralytics already writes ``names``, ``imgsz``, ``stride`` and friends into
    ``metadata_props``; this adds ``nc`` and, from the training ``data.yaml`` when found,
    ``l``, ``th``, ``n``, ``grouping``, ``max_iou`` and ``tiles``, so the runtime can check the
    model fits and cut frames the way the training set was cut.
    """
    weights, out = Path(weights), Path(out)
    if not weights.is_file():
        raise TrainingError(f"weights {weights} not found")
    offline_environment(out.parent / ".export")
    yolo = _yolo()(str(weights))
    made = Path(yolo.export(format="onnx", imgsz=imgsz, opset=opset, dynamic=False,
                            simplify=True, half=False, batch=1, device="cpu"))
    import onnx

    proto = onnx.load(str(made))
    meta = {p.key: p.value for p in proto.metadata_props}
    meta["nc"] = str(len(yolo.names))
    meta.update(_dataset_meta(yolo))
    meta.update(extra_meta or {})
    del proto.metadata_props[:]
    for key, value in meta.items():
        proto.metadata_props.add(key=key, value=str(value))
    out.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(proto, str(out))
    return out


def _dataset_meta(yolo) -> dict[str, str]:
    """l, th, n, grouping, max_iou, tiles of the weights' training set (from its data.yaml)."""
    import yaml

    data = (getattr(yolo, "ckpt", None) or {}).get("train_args", {}).get("data")
    if not data or not Path(data).is_file():
        return {}
    doc = yaml.safe_load(Path(data).read_text()) or {}
    return {k: str(doc[k]) for k in ("l", "th", "n", "grouping", "max_iou", "tiles") if k in doc}
