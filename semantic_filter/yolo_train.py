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
import signal
import sys
import time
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


class _Budget:
    """A wall-clock budget kept across resumed runs, and a graceful stop on SIGINT/SIGTERM.

    The seconds spent so far live in ``out/budget.json``, rewritten after every epoch, so a run
    resumed after an interruption spends only what is left. When the budget is used up or a stop
    signal arrives, the trainer is told to stop after the current batch: ultralytics then
    validates and saves ``last.pt`` as after any epoch, and nothing trained is lost.

    ultralytics strips the optimizer from ``last.pt`` when a run ends, however it ends, so
    every saved checkpoint is also copied whole to ``resume.pt``, which a resumed run starts from.
    """

    def __init__(self, path: Path, hours: float | None):
        self.path = path
        doc = json.loads(path.read_text()) if path.is_file() else {}
        self.spent = float(doc.get("spent_s", 0.0))
        self.progress = {k: doc[k] for k in ("epoch", "epochs") if k in doc}
        self.limit = None if hours is None else float(hours) * 3600.0
        self.started = time.monotonic()
        self.signalled = False

    @property
    def now_spent(self) -> float:
        return self.spent + time.monotonic() - self.started

    def exhausted(self) -> bool:
        return self.limit is not None and self.now_spent >= self.limit

    def save(self, **progress) -> None:
        self.progress.update(progress)
        doc = {"spent_s": round(self.now_spent, 1), "budget_s": self.limit, **self.progress}
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(doc, indent=2))
        tmp.replace(self.path)

    def attach(self, yolo) -> None:
        def on_batch_end(trainer):
            if self.signalled or self.exhausted():
                trainer.stop = True

        def on_model_save(trainer):  # after every epoch
            shutil.copyfile(trainer.last, Path(trainer.last).with_name("resume.pt"))
            self.save(epoch=int(trainer.epoch) + 1, epochs=int(trainer.epochs))

        yolo.add_callback("on_train_batch_end", on_batch_end)
        yolo.add_callback("on_model_save", on_model_save)

    def __enter__(self):
        self._old = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._on_signal)
        return self

    def _on_signal(self, signum, frame):
        log.warning("signal %d: training stops after this batch and keeps last.pt", signum)
        self.signalled = True

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self.save()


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
    budget_hours: float | None = None,
    resume: bool = False,
    **overrides,
) -> dict:
    """Train a YOLOv8 detector from scratch, offline, and validate its weights.

    Args:
        data: a dataset folder (holding ``data.yaml``) or the yaml itself.
        model: an ultralytics model yaml (``yolov8n.yaml``); a ``.pt`` only if it exists here.
        epochs, imgsz, batch, seed: as ultralytics takes them.
        device: ``cpu`` or a CUDA index such as ``0``.
        out: the run folder; weights land in ``out/train/weights/{last,best}.pt``.
        workers: dataloader workers (0 keeps everything in this process).
        budget_hours: stop once this much wall-clock time has been spent in this run folder,
            over all resumed runs together (None: no limit). The learning-rate schedule follows
            ``epochs``, so choose epochs that fit the budget.
        resume: go on from ``out/train/weights/resume.pt`` if it exists (the last epoch's
            weights, optimizer state and arguments), else start afresh; a run that trained all
            its epochs or spent its budget is only validated.
        **overrides: any other ultralytics train argument (``lr0``, ``mosaic``...).

    Returns:
        ``{"weights": path of last.pt, "metrics": [ClassMetrics as dict...], "spent_s": float}``,
        the metrics also written to ``out/metrics.json`` and ``out/metrics.md``.
    """
    data = Path(data)
    data_yaml = data / "data.yaml" if data.is_dir() else data
    if not data_yaml.is_file():
        raise TrainingError(f"{data_yaml} not found; build it with `python -m semantic_filter dataset`")
    if model.endswith(".pt") and not Path(model).is_file():
        raise TrainingError(f"weights {model} not found here (pre-trained weights are never downloaded)")
    out = Path(out).resolve()
    offline_environment(out)
    last = out / "train" / "weights" / "last.pt"
    saved = last.with_name("resume.pt")
    budget = _Budget(out / "budget.json", budget_hours)
    done = resume and saved.is_file() and _finished(saved)
    final: dict = {}  # the validation ultralytics ends a training run with
    if not done and not budget.exhausted():
        args = dict(data=str(data_yaml), epochs=epochs, imgsz=imgsz, device=device, batch=batch,
                    workers=workers, seed=seed, project=str(out), name="train", exist_ok=True,
                    amp=False, plots=False, pretrained=False, verbose=False, max_det=MAX_DET)
        args.update(overrides)
        if resume and saved.is_file():
            yolo = _yolo()(str(saved))
            args = {"resume": True, "device": device, "workers": workers, "batch": batch}
        else:
            yolo = _yolo()(model)
        budget.attach(yolo)
        yolo.add_callback("on_train_end", lambda t: final.update(metrics=t.validator.metrics))
        with budget:
            yolo.train(**args)
    if not last.is_file():
        raise TrainingError(f"{out}: no last.pt was written (the budget was spent before an epoch)")
    if final.get("metrics") is not None and _same_weights(last, last.with_name("best.pt")):
        # ultralytics' last act was to validate best.pt; with the same weights as last.pt
        # (so after ``val=False``, which validates the final epoch only) that is last.pt's.
        rows = metrics_table(final["metrics"])
        _write_metrics(out, rows)
    else:
        rows = validate(last, data_yaml, imgsz=imgsz, device=device, out=out,
                        max_det=int(overrides.get("max_det", MAX_DET)))
    return {"weights": str(last), "metrics": [asdict(r) for r in rows],
            "spent_s": round(budget.now_spent, 1)}


def _finished(checkpoint: Path) -> bool:
    """Whether a checkpoint's run has trained all its epochs."""
    import torch

    ckpt = torch.load(str(checkpoint), map_location="cpu", weights_only=False)
    epochs = int((ckpt.get("train_args") or {}).get("epochs", 0))
    return ckpt.get("optimizer") is None or int(ckpt.get("epoch", -1)) + 1 >= epochs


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
    _write_metrics(out, rows)
    log.info("validation of %s:\n%s", weights, format_table(rows))
    return rows


def _write_metrics(out: Path, rows: list[ClassMetrics]) -> None:
    (out / "metrics.json").write_text(json.dumps([asdict(r) for r in rows], indent=2))
    (out / "metrics.md").write_text(format_table(rows) + "\n")


def _same_weights(a: Path, b: Path) -> bool:
    """Whether two checkpoints hold the same network weights."""
    import torch

    if not (a.is_file() and b.is_file()):
        return False
    sa, sb = (torch.load(str(f), map_location="cpu", weights_only=False) for f in (a, b))
    ma, mb = (c.get("ema") or c.get("model") for c in (sa, sb))
    da, db = ma.state_dict(), mb.state_dict()
    return da.keys() == db.keys() and all(torch.equal(da[k], db[k]) for k in da)


def export_onnx(
    weights: str | Path, out: str | Path, imgsz: int = 320, opset: int = 12,
    extra_meta: dict[str, str] | None = None,
) -> Path:
    """Export trained weights to an ONNX model with a dynamic batch and our metadata added.

    The batch axis is dynamic, so the run-time filter sends a frame's tiles through in one run
    (ultralytics' ``dynamic=True`` frees the image axes too; the side the model was trained
    at stays in the metadata's ``imgsz``, which the runtime reads).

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
    made = Path(yolo.export(format="onnx", imgsz=imgsz, opset=opset, dynamic=True,
                            simplify=True, half=False, batch=4, device="cpu"))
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
    """l, th, n, grouping, labels, cell, max_iou, tiles of the weights' training set."""
    import yaml

    data = (getattr(yolo, "ckpt", None) or {}).get("train_args", {}).get("data")
    if not data or not Path(data).is_file():
        return {}
    doc = yaml.safe_load(Path(data).read_text()) or {}
    keys = ("l", "th", "n", "grouping", "labels", "cell", "max_iou", "tiles")
    return {k: str(doc[k]) for k in keys if k in doc}
