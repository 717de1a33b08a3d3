"""GgcmFilter: drop the keypoints whose own patch falls in chosen GGCM-E classes (the direct filter).

The paper found dropping class 6 (the most textured patches, GGCM-E = 16 for l = 16) best on
KITTI 07; any set of classes can be chosen. The filter is a plain object with ``name`` and
``keep``: it fits pyvslam's structural hook without importing it. Its ``detection_mask`` (used
with ``features.use_detection_mask``) classifies a grid of patches instead, so the odometry can
spend its feature budget off the dropped texture.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable

import numpy as np

from .ggcm import GgcmError, as_gray, check_params, class_count, ggcm_classes, ggcm_e_at

log = logging.getLogger(__name__)

ARG_KEYS = ("classes", "l", "th", "n", "stride")
# The largest patch side: the paper's 33 px describe a keypoint's neighbourhood; the cost grows
# with n squared per keypoint (n = 1001 took 150 s for 30 frames), and a patch this wide is no
# longer the keypoint's own texture.
MAX_PATCH_PX = 129


class GgcmFilter:
    """Drops keypoints whose n x n patch has a GGCM-E class in ``classes``.

    Args:
        classes: the classes to drop, a subset of 1..C (C = 6 for l = 16); None = the top
            class C alone (class 6 for l = 16, the paper's best on KITTI 07).
        l: regions per patch (a perfect square).
        th: energy threshold of a textured region.
        n: patch side in pixels.
        stride: cell size in pixels of :meth:`detection_mask`'s grid.
    """

    name = "ggcm"

    def __init__(
        self,
        classes: Iterable[int] | None = None,
        l: int = 16,
        th: float = 0.25,
        n: int = 33,
        stride: int = 16,
    ):
        check_params(n, l, th)
        if n % 2 == 0 or n > MAX_PATCH_PX:  # an even patch has no centre pixel to sit on
            raise GgcmError(
                f"patch size n={n} must be odd (the keypoint is its centre pixel) and at "
                f"most {MAX_PATCH_PX} px"
            )
        if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
            raise GgcmError(f"stride must be a positive number of pixels, got {stride!r}")
        self.l, self.th, self.n, self.stride = int(l), float(th), int(n), int(stride)
        top = class_count(self.l)
        self.classes = (top,) if classes is None else tuple(sorted({int(c) for c in classes}))
        bad = [c for c in self.classes if not 1 <= c <= top]
        if bad or not self.classes:
            raise GgcmError(
                f"classes must be a non-empty subset of 1..{top} for l={l}, got {classes!r}"
            )
        self._last = {"class_counts": [0] * (top + 1), "dropped": 0}

    @classmethod
    def from_args(cls, args: dict[str, str]) -> GgcmFilter:
        """Build from command-line strings: ``classes=6`` | ``5,6`` | ``all``, ``l=16``, ``th=0.25``, ``n=33``.

        Without ``classes`` the top class C is dropped (6 for l = 16).
        """
        unknown = sorted(set(args) - set(ARG_KEYS))
        if unknown:
            raise GgcmError(
                f"ggcm filter: unknown argument(s) {unknown}; allowed: {', '.join(ARG_KEYS)}"
            )
        try:
            l = int(args.get("l", "16"))
            th = float(args.get("th", "0.25"))
            n = int(args.get("n", "33"))
            stride = int(args.get("stride", "16"))
        except ValueError as exc:
            raise GgcmError(
                f"ggcm filter: l, n and stride must be integers and th a number ({exc})"
            ) from None
        if "classes" not in args:
            return cls(None, l=l, th=th, n=n, stride=stride)
        spec = str(args["classes"]).strip()
        if spec.lower() == "all":
            return cls(range(1, class_count(l) + 1), l=l, th=th, n=n, stride=stride)
        try:
            classes = [int(c) for c in spec.split(",") if c.strip()]
        except ValueError:
            raise GgcmError(
                f"ggcm filter: classes must be like 6, 5,6 or all, got {spec!r}"
            ) from None
        return cls(classes, l=l, th=th, n=n, stride=stride)

    def classify(self, image: np.ndarray, points_xy: np.ndarray) -> np.ndarray:
        """(N,) int64 GGCM-E class of each keypoint's patch (0 = no texture)."""
        return ggcm_classes(ggcm_e_at(image, points_xy, self.n, self.l, self.th), self.l)

    def keep(self, image: np.ndarray, points_xy: np.ndarray, sizes: np.ndarray) -> np.ndarray:
        """(N,) bool, False for keypoints whose class is one of ``classes``; inputs are not modified.

        Args:
            image: (H, W) uint8 gray (BGR is converted).
            points_xy: (N, 2) float32 pixels.
            sizes: (N,) keypoint diameters in pixels (unused: the patch size is fixed, as in the paper).
        """
        cls = self.classify(image, points_xy)
        drop = np.isin(cls, self.classes)
        counts = np.bincount(cls, minlength=class_count(self.l) + 1)
        self._last = {"class_counts": [int(c) for c in counts], "dropped": int(drop.sum())}
        log.debug(
            "ggcm filter: classes %s, dropped %d", self._last["class_counts"], self._last["dropped"]
        )
        return ~drop

    def detection_mask(self, image: np.ndarray) -> np.ndarray:
        """(H, W) uint8: 0 on the grid cells whose centre patch is in ``classes``, 255 elsewhere.

        The image is cut into ``stride`` x ``stride`` cells (the last row and column may be
        narrower) and each cell takes the class of the n x n patch at its centre. With
        ``features.use_detection_mask`` the odometry detects only where this is 255, so the
        feature budget is spent off the dropped texture instead of being thinned by ``keep``.
        """
        gray = as_gray(image)
        h, w = gray.shape
        s = self.stride
        ys = np.minimum(np.arange(0, h, s) + s // 2, h - 1)
        xs = np.minimum(np.arange(0, w, s) + s // 2, w - 1)
        centres = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2).astype(np.float64)
        drop = np.isin(self.classify(gray, centres), self.classes).reshape(len(ys), len(xs))
        cells = np.where(drop, 0, 255).astype(np.uint8)
        return np.ascontiguousarray(np.repeat(np.repeat(cells, s, 0), s, 1)[:h, :w])

    def stats(self) -> dict:
        """The last frame's ``{"class_counts": [count of class 0, 1, ..., C], "dropped": int}``."""
        return {"class_counts": list(self._last["class_counts"]), "dropped": self._last["dropped"]}

    def __repr__(self) -> str:
        return (
            f"GgcmFilter(classes={self.classes}, l={self.l}, th={self.th}, n={self.n}, "
            f"stride={self.stride})"
        )
