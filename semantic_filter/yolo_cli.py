"""The YOLO subcommands of ``python -m semantic_filter``: dataset, train, val, export.

Each only parses its arguments and calls a public function of :mod:`semantic_filter.yolo_dataset`
or :mod:`semantic_filter.yolo_train` (the latter needs the optional ``train`` extra).
"""

from __future__ import annotations

import argparse
import functools
import json
import sys

#: Every clip in ../shared/data, the default sources of the training set.
SHARED_CLIPS = (
    "KITTI/07",
    "KITTI/06",
    "TUM/fr3_long_office_household_sparse",
    "TUM/fr2_desk_sparse",
)


def _one_line(func):
    """Print the YOLO modules' own errors (all ValueError subclasses) as one line, exit 1."""

    @functools.wraps(func)
    def run(args: argparse.Namespace) -> int:
        from .yolo_dataset import DatasetBuildError
        from .yolo_onnx import ModelLoadError
        from .yolo_train import TrainingError

        try:
            return func(args)
        except (DatasetBuildError, TrainingError, ModelLoadError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1

    return run


@_one_line
def _dataset(args: argparse.Namespace) -> int:
    from .yolo_dataset import export_dataset

    summary = export_dataset(
        args.seq or list(SHARED_CLIPS), args.out, data_root=args.data_root, synth=args.synth,
        l=args.l, th=args.th, n=args.n, every=args.every, grouping=args.grouping,
        val_fraction=args.val_fraction, seed=args.seed, n_features=args.n_features,
        max_boxes=args.max_boxes, max_iou=args.max_iou, tiles=args.tiles,
        labels=args.labels, cell=args.cell, block=args.block, gap=args.gap,
    )
    print(json.dumps({"frames": summary.frames, "boxes": summary.boxes}))
    print(f"wrote {summary.root / 'data.yaml'}")
    return 0


def _overrides(pairs: list[str]) -> dict:
    """``["mosaic=0.5", "cache=ram"]`` -> ``{"mosaic": 0.5, "cache": "ram"}`` (YAML scalars)."""
    import yaml

    from .yolo_train import TrainingError

    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise TrainingError(f"--set {pair!r}: expected KEY=VALUE such as mosaic=0.5")
        out[key] = yaml.safe_load(value)
    return out


@_one_line
def _train(args: argparse.Namespace) -> int:
    from .yolo_train import ClassMetrics, format_table, train

    result = train(args.data, model=args.model, epochs=args.epochs, imgsz=args.imgsz,
                   device=args.device, out=args.out, batch=args.batch, seed=args.seed,
                   workers=args.workers, budget_hours=args.budget_hours, resume=args.resume,
                   **_overrides(args.set))
    print(format_table([ClassMetrics(**r) for r in result["metrics"]]))
    print(f"weights: {result['weights']} ({result['spent_s'] / 3600:.2f} h spent)")
    return 0


@_one_line
def _val(args: argparse.Namespace) -> int:
    if not (args.weights and args.data) and not (args.model and args.clip):
        print("error: val needs --weights and --data (mAP), or --model and --clip "
              "(keypoint level), or both", file=sys.stderr)
        return 2
    if args.weights and args.data:
        from .yolo_train import format_table, validate

        print(format_table(validate(args.weights, args.data, imgsz=args.imgsz,
                                    device=args.device, out=args.out)))
    if args.model and args.clip:
        print(json.dumps(_keypoint_level(args)))
    return 0


def _keypoint_level(args: argparse.Namespace) -> dict:
    """Keypoint-level precision and recall of an ONNX model's filter on whole clips, per conf."""
    from pyvslam.datasets import open_sequence

    from .yolo_onnx import YoloFilter
    from .yolo_regions import KeypointScore, odometry_extractor, score_filter

    extractor = odometry_extractor(args.n_features)
    report: dict = {"model": args.model, "every": args.every, "n_features": args.n_features,
                    "results": []}
    for conf in args.conf:
        flt = YoloFilter(args.model, classes=args.classes, conf=conf, nc=args.nc)
        meta = flt.detector.info.meta
        n, l, th = int(meta.get("n", 33)), int(meta.get("l", 16)), float(meta.get("th", 0.25))
        targets = tuple(i + 1 for i in flt.drop_ids)
        row: dict = {"conf": flt.detector.conf, "classes": list(targets), "clips": {}}
        total = KeypointScore()
        for clip in args.clip:
            seq = open_sequence(clip, data_root=args.data_root)
            frames = ((f.index, f.image) for i, f in enumerate(seq) if i % args.every == 0)
            score = score_filter(flt, frames, extractor, targets, n, l, th)
            row["clips"][clip] = score.to_json()
            total = total + score
        row["all"] = total.to_json()
        report["results"].append(row)
    return report


@_one_line
def _export(args: argparse.Namespace) -> int:
    from .yolo_train import export_onnx

    meta = {} if args.conf is None else {"conf": str(args.conf)}
    out = export_onnx(args.weights, args.out, imgsz=args.imgsz, opset=args.opset, extra_meta=meta)
    print(f"wrote {out}")
    return 0


def register(subparsers) -> None:
    """Add ``dataset``, ``train``, ``val`` and ``export`` to ``python -m semantic_filter``."""
    p = subparsers.add_parser("dataset", help="semantic patches -> a YOLO detection dataset")
    p.add_argument("--seq", nargs="+", help=f"sequence names (default: {' '.join(SHARED_CLIPS)})")
    p.add_argument("--data-root", help="folder holding TUM/ and KITTI/")
    p.add_argument("--synth", nargs="*", default=[], help="folders from `pyvslam synth --out`")
    p.add_argument("--out", required=True, help="a new or empty dataset folder")
    p.add_argument("--l", type=int, default=16, choices=(9, 16, 25), help="GGCM-E regions")
    p.add_argument("--th", type=float, default=0.25, help="GGCM-E energy threshold")
    p.add_argument("--n", type=int, default=33, help="patch (and box) side, pixels")
    p.add_argument("--every", type=int, default=1, help="use every k-th frame")
    p.add_argument("--n-features", type=int, default=2000, help="ORB features per frame")
    p.add_argument("--grouping", choices=("eq11", "raw"), default="eq11",
                   help="eq11: the paper's classes; raw: the l GGCM-E counts as classes")
    p.add_argument("--max-boxes", type=int, default=None,
                   help="at most this many boxes per frame, a seeded random subset (CPU training)")
    p.add_argument("--max-iou", type=float, default=None,
                   help="keep a seeded greedy subset of boxes overlapping by at most this IoU")
    p.add_argument("--tiles", action="store_true",
                   help="write square tiles of each frame's short side (boxes stay large)")
    p.add_argument("--labels", choices=("inliers", "regions"), default="inliers",
                   help="inliers: a box per semantic patch (the paper); regions: boxes over "
                   "areas of one class, from every keypoint's patch")
    p.add_argument("--cell", type=int, default=32, help="region labels' cell side, pixels")
    p.add_argument("--val-fraction", type=float, default=0.2)
    p.add_argument("--block", type=int, default=None,
                   help="split by blocks of this many consecutive frames (default: by frame)")
    p.add_argument("--gap", type=int, default=0,
                   help="with --block: leave out training frames this close to a validation frame")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_dataset)

    p = subparsers.add_parser("train", help="train YOLOv8 offline (needs the train extra)")
    p.add_argument("--data", required=True, help="dataset folder or its data.yaml")
    p.add_argument("--model", default="yolov8n.yaml", help="model yaml (built from scratch)")
    p.add_argument("--epochs", type=int, default=50)
    p.add_argument("--imgsz", type=int, default=320)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--device", default="cpu", help="cpu or a CUDA index such as 0")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=0, help="dataloader workers")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="any other ultralytics train argument (time=1.4, close_mosaic=5 ...)")
    p.add_argument("--budget-hours", type=float, default=None,
                   help="stop once this much wall-clock time is spent in --out (resumed runs "
                   "included)")
    p.add_argument("--resume", action="store_true",
                   help="go on from --out's last checkpoint (after an interruption or a spent budget)")
    p.add_argument("--out", default="results/yolo_train", help="run folder")
    p.set_defaults(func=_train)

    p = subparsers.add_parser(
        "val", help="P/R/mAP@0.5 per class of trained weights; keypoint-level P/R of a model"
    )
    p.add_argument("--weights", help="weights from `train` (mAP on --data's validation split)")
    p.add_argument("--data", help="the dataset's data.yaml")
    p.add_argument("--imgsz", type=int, default=320)
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", default="results/yolo_val")
    p.add_argument("--model", help="an ONNX model: its filter scored keypoint by keypoint")
    p.add_argument("--clip", nargs="+", help="sequences (KITTI/06, a synth folder) to score on")
    p.add_argument("--data-root", help="folder holding TUM/ and KITTI/")
    p.add_argument("--classes", default="6", help="the paper classes the filter drops")
    p.add_argument("--conf", type=float, nargs="+", default=[None],
                   help="detection thresholds to score at, one result each (default: the "
                   "model's own, from its metadata)")
    p.add_argument("--nc", type=int, default=6, help="the model's class count")
    p.add_argument("--every", type=int, default=1, help="score every k-th frame")
    p.add_argument("--n-features", type=int, default=2000, help="ORB keypoints per frame")
    p.set_defaults(func=_val)

    p = subparsers.add_parser("export", help="trained weights -> ONNX with class metadata")
    p.add_argument("--weights", required=True, help="best.pt from `train`")
    p.add_argument("--imgsz", type=int, default=320)
    p.add_argument("--opset", type=int, default=12)
    p.add_argument("--conf", type=float, default=None,
                   help="the filter's default detection threshold, kept in the model's metadata")
    p.add_argument("--out", required=True, help="the .onnx file to write")
    p.set_defaults(func=_export)
