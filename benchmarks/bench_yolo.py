"""Speed of the YOLO filter (onnxruntime, CPU) and the effect of ``every=k`` on the VO's ATE.

    python benchmarks/bench_yolo.py --data-root ../shared/data [--threads 2] [--frames 60] [--model M]
    python benchmarks/bench_yolo.py --data-root ../shared/data --ate --every 1 3
    python benchmarks/bench_yolo.py --data-root ../shared/data --whole --rounds 3   # tiles vs strip

Speed: milliseconds per KITTI 07 frame (1226 x 370) of ``YoloFilter.keep`` on 2000 keypoints
(tiling + letterbox + network + decode + mask), after 5 warm-up frames; median and 90th
percentile. A model trained on tiles sees 4 tiles per KITTI frame, in one batch where its
ONNX file has a dynamic batch axis (``batched``), else one run per tile; the time of one tile
on its own is reported too (``tile_median_ms``).
ATE: ``pyvslam.run`` on KITTI 07 with the filter, for each ``every``, and without a filter.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def speed(data_root: str, threads: int, frames: int, every: int, model: str | None = None,
          whole: bool = False) -> dict:
    from pyvslam.datasets import open_sequence
    from semantic_filter.yolo_onnx import YoloFilter

    seq = open_sequence("KITTI/07", data_root=data_root)
    flt = YoloFilter(model, threads=threads, every=every, whole=whole)
    rng = np.random.default_rng(0)
    images = [seq.frame(i).image for i in range(min(frames + 5, len(seq)))]
    h, w = images[0].shape
    pts = np.column_stack([rng.uniform(0, w, 2000), rng.uniform(0, h, 2000)]).astype(np.float32)
    sizes = np.full(2000, 31.0, np.float32)
    times = []
    for i, image in enumerate(images):
        t0 = time.perf_counter()
        flt.keep(image, pts, sizes)
        if i >= 5:
            times.append(1000 * (time.perf_counter() - t0))
    t = np.asarray(times)
    tile = _tile_ms(flt, images[0])
    info = flt.detector.info
    return {"model": str(info.path), "imgsz": info.imgsz, "batched": info.batched, "whole": whole,
            "frames": len(t), "threads": threads, "every": every, "tiles": info.tiles,
            "tile_median_ms": tile,
            "median_ms": round(float(np.median(t)), 2), "p90_ms": round(float(np.percentile(t, 90)), 2),
            "mean_ms": round(float(t.mean()), 2)}


def _tile_ms(flt, image: np.ndarray, runs: int = 20) -> float:
    """Median ms of one network run (letterbox + session + decode) on one square tile."""
    side = min(image.shape)
    tile = np.ascontiguousarray(image[:side, :side])
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        flt.detector(tile)
        times.append(1000 * (time.perf_counter() - t0))
    return round(float(np.median(times[3:])), 2)


def ate(data_root: str, every: int | None) -> dict:
    """ATE of KITTI 07 with the YOLO filter at ``every`` (None: no filter)."""
    import pyvslam

    flt = "none" if every is None else "yolo"
    args = {} if every is None else {"every": str(every)}
    res = pyvslam.run("KITTI/07", data_root=data_root, filter=flt, filter_args=args, write=False)
    return {"filter": flt, "every": every, "ate_rmse_m": None if res.ate is None else round(res.ate.rmse, 3),
            "counts": res.counts, "seconds": round(res.seconds, 1)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--data-root", required=True)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--every", type=int, nargs="+", default=[1])
    p.add_argument("--ate", action="store_true", help="also run the VO for each --every")
    p.add_argument("--model", help="an ONNX model (default: the shipped one)")
    p.add_argument("--whole", action="store_true",
                   help="also time the whole frame as one strip (whole=1), alternating rounds")
    p.add_argument("--rounds", type=int, default=1, help="rounds of each way")
    args = p.parse_args()
    if args.ate:
        print(json.dumps(ate(args.data_root, None)))
    for k in args.every:
        for _ in range(args.rounds):
            for whole in (False, True) if args.whole else (False,):
                print(json.dumps(speed(args.data_root, args.threads, args.frames, k, args.model,
                                       whole)))
        if args.ate:
            print(json.dumps(ate(args.data_root, k)))


if __name__ == "__main__":
    main()
