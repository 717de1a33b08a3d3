"""Pictures of GGCM-E classes: keypoints coloured by class, the dropped ones crossed out.

Like Figures 4 and 5 of the paper. matplotlib is imported here only (it comes with evo).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np

from .direct import GgcmFilter
from .ggcm import as_gray, class_count, grid_side

log = logging.getLogger(__name__)


def class_labels(l: int = 16) -> list[str]:
    """A name per class 0..C, with the GGCM-E counts it holds, e.g. ``"1: GGCM-E 1-3"``."""
    c = grid_side(l) - 1
    top = class_count(l)
    names = ["0: no texture"]
    for k in range(1, top):
        lo, hi = (k - 1) * c + 1, min(k * c, l - 1)
        names.append(f"{k}: GGCM-E {lo}-{hi}")
    names.append(f"{top}: GGCM-E {l}")
    return names


def show_classes(
    image: np.ndarray,
    out: str | Path,
    drop: Iterable[int] | None = None,
    l: int = 16,
    th: float = 0.25,
    n: int = 33,
    n_features: int = 2000,
    title: str | None = None,
    keypoints: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict:
    """Classify keypoints' patches and draw them into a PNG.

    Args:
        image: (H, W) uint8 gray or BGR.
        out: the PNG to write.
        drop: the classes a GgcmFilter would drop (crossed out); None = the top class.
        l, th, n: GGCM-E parameters; n_features: ORB keypoints to detect without ``keypoints``.
        title: a line above the picture.
        keypoints: ``(points_xy (N, 2) float32 pixels, sizes (N,) float32)`` to draw, e.g. the
            ones a VO hands its filter; None detects ``n_features`` plain ORB keypoints.

    Returns:
        the filter's stats for this image: ``{"class_counts": [...], "dropped": int}``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    gray = as_gray(image)
    flt = GgcmFilter(drop, l=l, th=th, n=n)
    if keypoints is None:
        kps = cv2.ORB_create(n_features).detect(gray, None)
        keypoints = (np.float32([k.pt for k in kps]).reshape(-1, 2), np.float32([k.size for k in kps]))
    pts, sizes = keypoints
    cls = flt.classify(gray, pts)
    dropped = ~flt.keep(gray, pts, sizes)
    top = class_count(l)
    colours = plt.get_cmap("viridis")(np.linspace(0, 1, top + 1))
    colours[0] = (0.6, 0.6, 0.6, 1.0)  # class 0 in grey: it is not one of the texture classes
    h, w = gray.shape
    fig, ax = plt.subplots(figsize=(min(16, w / 60), min(16, w / 60) * h / w + 0.9), dpi=100)
    ax.imshow(gray, cmap="gray", vmin=0, vmax=255)
    for k, name in enumerate(class_labels(l)):
        sel = cls == k
        ax.scatter(pts[sel, 0], pts[sel, 1], s=9, color=colours[k], label=f"{name} ({sel.sum()})")
    ax.scatter(
        pts[dropped, 0],
        pts[dropped, 1],
        s=22,
        marker="x",
        color="red",
        linewidths=0.8,
        label=f"dropped, classes {','.join(map(str, flt.classes))} ({dropped.sum()})",
    )
    ax.set_axis_off()
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.01), ncol=4, fontsize=7, frameon=False)
    ax.set_title(
        title or f"GGCM-E classes (l={l}, th={th}, n={n}) of {len(pts)} ORB keypoints", fontsize=9
    )
    fig.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    log.info("wrote %s: %s", out, flt.stats())
    return flt.stats()
