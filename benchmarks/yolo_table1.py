"""The paper's Table 1 with our data: mAP@0.5 by l and grouping, each trained with the same budget.

    python benchmarks/yolo_table1.py --data-root ../shared/data --synth DIR [DIR ...] \
        --out /work/t1 --epochs 2 --budget-hours 1 [--fraction 0.5] [--variants r9 r16 ...]

Each variant is a dataset (``python -m semantic_filter dataset``, square tiles, split by blocks of
30 frames with a 5-frame gap), a YOLOv8n trained from scratch on it at imgsz 192 for the same
epochs on the same share of its training set (a wall-clock budget, the same for all, stops a
variant early only if it is reached), and its validation P/R/mAP@0.5:

- ``r9``, ``r16``, ``r25``: region labels (every keypoint's patch class, boxes over cells of one
  class), Eq. 11 classes at l = 9, 16, 25 (5, 6, 7 classes);
- ``raw16``: region labels, the 16 raw GGCM-E counts as classes (Table 1's "16 classes");
- ``i16``: the paper's labels (a box at each semantic patch of a RANSAC inlier), l = 16.

Each Eq. 11 variant is also exported to ONNX and scored keypoint by keypoint on the KITTI 06 clip,
which no variant trains on (``python -m semantic_filter val --model --clip``: the filter drops
the top class, C = 5, 6, 7 for l = 9, 16, 25, at ``--conf``): precision is the share of the dropped
keypoints whose own patch is of that class, recall the share of that class's keypoints dropped.

Everything is resumable: a dataset already built is reused, and a training run interrupted (or
stopped by its budget) goes on where it stopped when the command is run again. The table is
printed and written to ``OUT/table1.md`` with the paper's figures beside ours.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

#: name -> (dataset options, the paper's mAP@0.5 % for that l and grouping)
VARIANTS = {
    "r9": ({"labels": "regions", "l": 9, "grouping": "eq11"}, 70.2),
    "r16": ({"labels": "regions", "l": 16, "grouping": "eq11"}, 82.4),
    "r25": ({"labels": "regions", "l": 25, "grouping": "eq11"}, 78.3),
    "raw16": ({"labels": "regions", "l": 16, "grouping": "raw"}, 49.1),
    "i16": ({"labels": "inliers", "l": 16, "grouping": "eq11", "max_iou": 0.15}, 82.4),
}

#: The real clips trained on; KITTI/06 stays out, for the keypoint-level check on an unseen clip.
TRAIN_CLIPS = ("KITTI/07", "TUM/fr1_rpy", "TUM/fr3_long_office_household_sparse",
               "TUM/fr2_desk_sparse")

#: The training recipe every variant gets (gray images: no hue or saturation jitter).
RECIPE = {"cache": "ram", "close_mosaic": 1, "scale": 0.25, "hsv_h": 0.0, "hsv_s": 0.0,
          "hsv_v": 0.2, "val": False, "patience": 1000}


def run_variant(name: str, args: argparse.Namespace) -> dict:
    from semantic_filter.yolo_dataset import export_dataset
    from semantic_filter.yolo_train import train

    options, paper = VARIANTS[name]
    data = args.out / f"ds_{name}"
    if not (data / "data.yaml").is_file():
        if data.exists():  # a build interrupted before its data.yaml: start it again
            import shutil

            shutil.rmtree(data)
        export_dataset(TRAIN_CLIPS, data, data_root=args.data_root, synth=args.synth,
                       tiles=True, block=30, gap=5, **options)
    result = train(data, epochs=args.epochs, imgsz=args.imgsz, batch=32,
                   out=args.out / f"train_{name}", budget_hours=args.budget_hours, resume=True,
                   fraction=args.fraction, **RECIPE)
    overall = result["metrics"][0]
    summary = json.loads((data / "summary.json").read_text())
    kp = keypoint_level(result["weights"], args, len(summary["names"]), options) or {}
    return {"variant": name, "labels": options["labels"], "l": options["l"],
            "grouping": options["grouping"], "classes": len(summary["names"]),
            "train_tiles": summary["frames"]["train"], "val_tiles": summary["frames"]["val"],
            "precision": overall["precision"], "recall": overall["recall"],
            "map50": overall["map50"], "paper_map50": paper, "spent_s": result["spent_s"],
            "weights": result["weights"], "kp_precision": kp.get("precision"),
            "kp_recall": kp.get("recall")}


def keypoint_level(weights: str, args: argparse.Namespace, nc: int, options: dict) -> dict | None:
    """Keypoint-level P/R of the top Eq. 11 class on the unseen KITTI 06 clip (None for raw)."""
    if options["grouping"] != "eq11":
        return None
    from pyvslam.datasets import open_sequence
    from semantic_filter.yolo_onnx import YoloFilter
    from semantic_filter.yolo_regions import odometry_extractor, score_filter
    from semantic_filter.yolo_train import export_onnx

    onnx = Path(weights).with_suffix(".onnx")
    export_onnx(weights, onnx, imgsz=args.imgsz)
    flt = YoloFilter(onnx, classes=str(nc), nc=nc, conf=args.conf)
    seq = open_sequence("KITTI/06", data_root=args.data_root)
    frames = ((f.index, f.image) for i, f in enumerate(seq) if i % 4 == 0)
    score = score_filter(flt, frames, odometry_extractor(), (nc,), l=options["l"])
    return score.to_json()


def table(rows: list[dict]) -> str:
    head = ("| variant | labels | l | classes | train / val tiles | P % | R % | mAP@0.5 % "
            "| paper mAP@0.5 % | hours | KITTI 06 keypoints: P % | R % |")
    lines = [head, "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['labels']} | {r['l']} | {r['classes']} ({r['grouping']}) "
            f"| {r['train_tiles']} / {r['val_tiles']} | {100 * r['precision']:.1f} "
            f"| {100 * r['recall']:.1f} | {100 * r['map50']:.1f} | {r['paper_map50']:.1f} "
            f"| {r['spent_s'] / 3600:.2f} | {_pct(r['kp_precision'])} | {_pct(r['kp_recall'])} |")
    return "\n".join(lines)


def _pct(x: float | None) -> str:
    return "-" if x is None or math.isnan(x) else f"{100 * x:.1f}"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--data-root", required=True)
    p.add_argument("--synth", nargs="*", default=[], help="folders from `pyvslam synth --out`")
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--budget-hours", type=float, default=1.0, help="per variant")
    p.add_argument("--epochs", type=int, default=2, help="per variant (the schedule's length)")
    p.add_argument("--fraction", type=float, default=1.0,
                   help="train on this share of each training set (ultralytics' fraction)")
    p.add_argument("--imgsz", type=int, default=192)
    p.add_argument("--conf", type=float, default=0.1, help="threshold of the keypoint scores")
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in args.variants:
        rows.append(run_variant(name, args))
        (args.out / "table1.json").write_text(json.dumps(rows, indent=2))
    text = table(rows)
    (args.out / "table1.md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
