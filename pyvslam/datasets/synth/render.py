"""Rendering a :class:`~.scene.Scene`: a z-buffer of exact ray hits, then mipmapped sampling.

Each rectangle is projected to find the pixels it may cover; the ray of each such pixel is
intersected with the rectangle exactly, and the nearest hit wins (a z-buffer). The hit gives
texture coordinates and, from the ray's derivatives, the pixel's footprint in texels, which picks
the mip level: distant or grazing textures are pre-filtered instead of aliased. Pixels on a
boundary between two surfaces are supersampled (4 rays), so silhouettes do not crawl either.

All geometry is done in the camera frame, where the ray of pixel (u, v) is
d = ((u - cx) / fx, (v - cy) / fy, 1) and the hit at ray parameter lam has depth z = lam. With a
distorted camera the ray of (u, v) is the undistorted one (:mod:`.lens`), so the image comes out
distorted. A rolling shutter is one pose per image row: the planes are brought into each row's
camera frame and every row intersects its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ...camera import Camera
from . import lens
from .scene import Scene

NEAR_M = 0.05  # hits closer than this are ignored (the camera is never inside a wall)
# Rotated-grid offsets (pixels) of the 4 sub-rays of a boundary pixel.
SUBSAMPLES = np.array([[0.125, 0.375], [-0.375, 0.125], [0.375, -0.125], [-0.125, -0.375]])


@dataclass(frozen=True)
class View:
    """One rendered image, before noise and quantization.

    Attributes:
        image: (H, W) float32 grey 0..255.
        plane: (H, W) int32 index of the rectangle seen at each pixel centre, -1 for sky.
        depth: (H, W) float32 z of the hit in the camera frame, metres (inf for sky).
    """

    image: np.ndarray
    plane: np.ndarray
    depth: np.ndarray


@dataclass(frozen=True)
class _Hits:
    """Ray hits, all (M,): plane index (-1 = none), depth z (m), texture coords s, t (m)."""

    plane: np.ndarray
    depth: np.ndarray
    s: np.ndarray
    t: np.ndarray
    footprint: np.ndarray  # texels per pixel step on the hit plane (picks the mip level)


class Renderer:
    """Renders one scene through one camera from any pose (or one pose per image row)."""

    def __init__(self, scene: Scene, camera: Camera) -> None:
        self.scene = scene
        self.camera = camera
        self.world = scene.plane_arrays()
        v, u = np.mgrid[0 : camera.height, 0 : camera.width]
        self._rays = self._ray_dirs(np.stack([u.ravel(), v.ravel()], axis=1))
        if camera.is_distorted:  # (H, W) ray coordinates, and their range per column and row
            self._xs = self._rays[:, 0].reshape(camera.height, camera.width)
            self._ys = self._rays[:, 1].reshape(camera.height, camera.width)
            self._col_range = (self._xs.min(axis=0), self._xs.max(axis=0))
            self._row_range = (self._ys.min(axis=1), self._ys.max(axis=1))
        else:  # separable: (1, W) and (H, 1)
            self._xs = ((np.arange(camera.width) - camera.cx) / camera.fx).astype(np.float32)[None]
            self._ys = ((np.arange(camera.height) - camera.cy) / camera.fy).astype(np.float32)[
                :, None
            ]

    @property
    def rays(self) -> np.ndarray:
        """(H * W, 3) float32 camera-frame rays (z = 1) of the pixel centres, row by row."""
        return self._rays

    def render(self, T_world_cam: np.ndarray) -> View:
        """Render the view from ``T_world_cam``: (4, 4) camera-to-world (metres), or (H, 4, 4)
        for a rolling shutter, where image row r is seen from pose r."""
        h, w = self.camera.height, self.camera.width
        poses = np.asarray(T_world_cam, np.float64).reshape(-1, 4, 4)
        if len(poses) not in (1, h):
            raise ValueError(f"render needs 1 or {h} (one per row) poses, got {len(poses)}")
        local = self._planes_in_camera(poses)
        hits = self._zbuffer(local)
        image = self._shade(local, hits, self._rays)
        plane = hits.plane.reshape(h, w)
        rows, cols = np.nonzero(_boundary(plane))
        if len(rows):
            centres = np.stack([cols, rows], axis=1).astype(np.float64)
            subpixels = (centres[None, :, :] + SUBSAMPLES[:, None, :]).reshape(-1, 2)
            rays = self._ray_dirs(subpixels)
            candidates = np.tile(_neighbour_planes(plane, rows, cols), (len(SUBSAMPLES), 1))
            ray_rows = np.tile(rows if len(poses) > 1 else np.zeros_like(rows), len(SUBSAMPLES))
            values = self._shade(local, _intersect(local, rays, candidates, ray_rows), rays)
            image[rows * w + cols] = values.reshape(len(SUBSAMPLES), -1).mean(axis=0)
        return View(
            image.reshape(h, w), plane.astype(np.int32), hits.depth.reshape(h, w).astype(np.float32)
        )

    def _ray_dirs(self, pixels: np.ndarray) -> np.ndarray:
        """(M, 2) pixel coordinates -> (M, 3) float32 camera-frame rays with z = 1."""
        cam = self.camera
        if cam.is_distorted:
            if hasattr(self, "_xs"):  # sub-pixels: interpolate the exact rays of the pixels
                return lens.interpolate_rays(self._xs, self._ys, pixels)
            return lens.pixel_rays(cam, pixels)
        x = (pixels[:, 0] - cam.cx) / cam.fx
        y = (pixels[:, 1] - cam.cy) / cam.fy
        return np.stack([x, y, np.ones_like(x)], axis=1).astype(np.float32)

    def _planes_in_camera(self, poses: np.ndarray) -> dict[str, np.ndarray]:
        """Plane geometry in the camera frame of each of the L poses: (L, P, ...) arrays."""
        if len(poses) == 1:
            local = {k: a[None] for k, a in self._planes_in_one(poses[0]).items()}
        else:
            local = self._planes_in_many(poses)
        local["size"] = self.world["size"]
        return local

    def _planes_in_many(self, poses: np.ndarray) -> dict[str, np.ndarray]:
        """:meth:`_planes_in_one` for (L, 4, 4) poses at once."""
        R, centre = poses[:, :3, :3], poses[:, :3, 3]
        corner = self.world["corner"][None] @ R - (centre[:, None, :] @ R)  # (L, P, 3)
        local = {k: self.world[k][None] @ R for k in ("u", "v", "n")}
        local["corner"] = corner
        for k in ("u", "v", "n"):
            local[f"k{k}"] = np.einsum("lpk,lpk->lp", corner, local[k])
        cam = self.camera
        tpm = np.broadcast_to(self.world["tpm"], corner.shape[:2])
        local["steps"] = np.stack(
            [
                local[k][..., axis] / focal
                for axis, focal in ((0, cam.fx), (1, cam.fy))
                for k in ("n", "u", "v")
            ]
            + [tpm],
            axis=-1,
        )
        return {k: a.astype(np.float32) for k, a in local.items()}

    def _planes_in_one(self, T_world_cam: np.ndarray) -> dict[str, np.ndarray]:
        """Plane geometry in one camera frame: unit axes (P, 3) and corner offsets (P,)."""
        R, centre = T_world_cam[:3, :3], T_world_cam[:3, 3]
        corner = (self.world["corner"] - centre) @ R  # R^T (corner - C), row-wise
        local = {k: self.world[k] @ R for k in ("u", "v", "n")}
        local["corner"] = corner
        for k in ("u", "v", "n"):  # the ray-independent parts of the hit equations
            local[f"k{k}"] = np.einsum("pk,pk->p", corner, local[k])
        cam = self.camera
        # per plane: the x and y components of n, u, v over the focal length, and texels/m
        local["steps"] = np.stack(
            [
                local[k][:, axis] / focal
                for axis, focal in ((0, cam.fx), (1, cam.fy))
                for k in ("n", "u", "v")
            ]
            + [self.world["tpm"]],
            axis=1,
        )
        return {k: a.astype(np.float32) for k, a in local.items()}

    def _zbuffer(self, local: dict[str, np.ndarray]) -> _Hits:
        """Nearest hit of every pixel-centre ray, rectangle by rectangle over its bounding box."""
        cam = self.camera
        shape = (cam.height, cam.width)
        depth = np.full(shape, np.inf, np.float32)
        plane = np.full(shape, -1, np.int64)
        buffers = [np.zeros(shape, np.float32) for _ in range(3)]  # s, t, footprint
        per_row = len(local["n"]) > 1
        for p, box in self._boxes(local):
            rows, cols = slice(box[1], box[3]), slice(box[0], box[2])
            x = self._xs[rows if self._xs.shape[0] > 1 else slice(None), cols]
            y = self._ys[rows, cols if self._ys.shape[1] > 1 else slice(None)]
            pose_rows = rows if per_row else slice(0, 1)  # (rows, 1) coefficients or (1, 1)
            # ray . axis for the rays d = (x, y, 1) of the box, for the normal and both edges
            nd, ud, vd = (
                x * a[:, 0:1] + y * a[:, 1:2] + a[:, 2:3]
                for a in (local[k][pose_rows, p] for k in ("n", "u", "v"))
            )
            kn, ku, kv = (local[k][pose_rows, p][:, None] for k in ("kn", "ku", "kv"))
            with np.errstate(divide="ignore", invalid="ignore"):
                lam = kn / nd
                sp = lam * ud - ku
                tp = lam * vd - kv
                footprint = _footprint(local["steps"][pose_rows, p][:, None, :], lam, nd, ud, vd)
                width, height = local["size"][p]
                win = (lam > NEAR_M) & (lam < depth[rows, cols]) & (sp >= 0) & (sp <= width)
                win &= (tp >= 0) & (tp <= height)
            np.copyto(depth[rows, cols], lam, where=win)
            plane[rows, cols][win] = p
            for buffer, value in zip(buffers, (sp, tp, footprint)):
                np.copyto(buffer[rows, cols], value, where=win)
        return _Hits(plane.ravel(), depth.ravel(), *(b.ravel() for b in buffers))

    def _boxes(self, local: dict[str, np.ndarray]) -> list[tuple[int, tuple[int, int, int, int]]]:
        """(plane, pixel box x0, y0, x1, y1 with exclusive ends) of every rectangle in view.

        With one pose per row, the box covers the rectangle as seen from five of the row poses
        (first, last and between): over a readout of tens of milliseconds the motion is smooth.
        """
        n_poses = len(local["n"])
        picks = np.unique(np.round(np.linspace(0, n_poses - 1, min(n_poses, 5))).astype(int))
        merged: dict[int, tuple[int, int, int, int]] = {}
        for i in picks:
            for p, box in self._boxes_one(local, int(i)):
                old = merged.get(p, box)
                merged[p] = (
                    min(old[0], box[0]),
                    min(old[1], box[1]),
                    max(old[2], box[2]),
                    max(old[3], box[3]),
                )
        return sorted(merged.items())

    def _boxes_one(self, local: dict[str, np.ndarray], i: int):
        """The boxes of :meth:`_boxes` for the pose ``i``."""
        edge_u = local["u"][i] * local["size"][:, :1]
        edge_v = local["v"][i] * local["size"][:, 1:]
        c = local["corner"][i].astype(np.float64)
        quads = np.stack([c, c + edge_u, c + edge_u + edge_v, c + edge_v], axis=1)  # (P, 4, 3)
        z = quads[:, :, 2]
        boxes = []
        for p in np.nonzero((z >= NEAR_M).any(axis=1))[0]:
            poly = quads[p] if (z[p] >= NEAR_M).all() else _clip_near(quads[p])
            box = self._pixel_box(poly)
            if box is not None:
                boxes.append((int(p), box))
        return boxes

    def _pixel_box(self, poly: np.ndarray) -> tuple[int, int, int, int] | None:
        """Pixel box (x0, y0, x1, y1), exclusive ends, of the camera-frame polygon (K, 3)."""
        cam = self.camera
        if cam.is_distorted:  # the columns/rows whose rays can reach the polygon's ray range
            x, y = poly[:, 0] / poly[:, 2], poly[:, 1] / poly[:, 2]
            cols = np.nonzero((self._col_range[1] >= x.min()) & (self._col_range[0] <= x.max()))[0]
            rows = np.nonzero((self._row_range[1] >= y.min()) & (self._row_range[0] <= y.max()))[0]
            if not len(cols) or not len(rows):
                return None
            x0, y0 = max(int(cols[0]) - 1, 0), max(int(rows[0]) - 1, 0)
            x1, y1 = min(int(cols[-1]) + 2, cam.width), min(int(rows[-1]) + 2, cam.height)
            return x0, y0, x1, y1
        u = cam.fx * poly[:, 0] / poly[:, 2] + cam.cx
        v = cam.fy * poly[:, 1] / poly[:, 2] + cam.cy
        x0, y0 = max(int(np.floor(u.min())) - 1, 0), max(int(np.floor(v.min())) - 1, 0)
        x1 = min(int(np.ceil(u.max())) + 2, cam.width)
        y1 = min(int(np.ceil(v.max())) + 2, cam.height)
        return (x0, y0, x1, y1) if x0 < x1 and y0 < y1 else None

    def _shade(self, local: dict[str, np.ndarray], hits: _Hits, rays: np.ndarray) -> np.ndarray:
        """Grey values of ``hits`` of ``rays`` ((M, 3)); sky where nothing was hit."""
        value = self._sky(rays)
        found = np.nonzero(hits.plane >= 0)[0]
        if len(found):
            which = hits.plane[found]
            value[found] = self._sample(which, hits.s[found], hits.t[found], hits.footprint[found])
        return value

    def _sky(self, rays: np.ndarray) -> np.ndarray:
        """A smooth sky: bright at the horizon, darker upwards (camera y is about world y)."""
        up = np.clip(-rays[:, 1] / np.sqrt(1.0 + rays[:, 0] ** 2 + rays[:, 1] ** 2), 0.0, 1.0)
        horizon, zenith = self.scene.sky_grey
        return (horizon + (zenith - horizon) * up).astype(np.float32)

    def _sample(
        self, which: np.ndarray, s: np.ndarray, t: np.ndarray, footprint: np.ndarray
    ) -> np.ndarray:
        """Trilinear texture lookup of hits on rectangles ``which`` at (s, t) metres."""
        out = np.empty(len(which), np.float32)
        level = np.log2(np.maximum(footprint, 1.0))
        key = which * 16 + np.minimum(level.astype(np.int64), 15)  # mip levels < 16
        small = key.astype(np.int16) if len(self.scene.planes) < 2000 else key
        order = np.argsort(small, kind="stable")  # radix sort for 16-bit keys
        groups, starts = np.unique(key[order], return_index=True)
        for g_key, lo, hi in zip(groups, starts, [*starts[1:], len(order)]):
            idx = order[lo:hi]
            plane = self.scene.planes[int(g_key // 16)]
            texture = self.scene.textures[plane.texture]
            top = len(texture.levels) - 1
            fine_level = min(int(g_key % 16), top)
            coarse_level = min(fine_level + 1, top)
            frac = np.clip(level[idx] - fine_level, 0.0, 1.0) if fine_level < top else 0.0
            x = s[idx] * plane.texels_per_m - 0.5  # texel centres sit at integer coordinates
            y = t[idx] * plane.texels_per_m - 0.5
            fine = _lookup(texture.levels[fine_level], x, y, fine_level, texture.wrap)
            coarse = _lookup(texture.levels[coarse_level], x, y, coarse_level, texture.wrap)
            out[idx] = (1.0 - frac) * fine + frac * coarse
        return out


def _footprint(steps, lam, nd, ud, vd):
    """Texels covered by one pixel step (the longer of the x and y steps) on the hit plane.

    The hit is P = lam d; a step of one pixel along image x moves it by lam (a - (n.a / n.d) d)
    with a = (1/fx, 0, 0) (and a = (0, 1/fy, 0) along y), n the plane normal. ``steps`` holds
    (n_x, u_x, v_x)/fx, (n_y, u_y, v_y)/fy and texels per metre, as (..., 7) broadcasting with
    ``lam``. (With lens distortion the true step differs by a few per cent: it only picks the
    mip level.)
    """
    steps = np.asarray(steps)
    longest = None
    for n_a, u_a, v_a in (np.moveaxis(steps[..., 0:3], -1, 0), np.moveaxis(steps[..., 3:6], -1, 0)):
        ratio = n_a / nd
        ds = u_a - ratio * ud
        dt = v_a - ratio * vd
        step = ds * ds + dt * dt
        longest = step if longest is None else np.maximum(longest, step)
    return lam * np.sqrt(longest) * steps[..., 6]


def _intersect(local, rays: np.ndarray, candidates: np.ndarray, ray_rows: np.ndarray) -> _Hits:
    """Nearest hit of each ray (M, 3) among its own candidate planes (M, K), -1 = none.

    ``ray_rows`` (M,) picks each ray's pose in ``local`` (all 0 for a single pose).
    """
    m = len(rays)
    best = _Hits(
        np.full(m, -1, np.int64),
        *(np.full(m, np.inf if i == 0 else 0.0, np.float32) for i in range(4)),
    )
    for p in _distinct(candidates).T:
        q = np.maximum(p, 0)
        nd, ud, vd = (np.einsum("mk,mk->m", rays, local[k][ray_rows, q]) for k in ("n", "u", "v"))
        with np.errstate(divide="ignore", invalid="ignore"):
            lam = local["kn"][ray_rows, q] / nd
            s = lam * ud - local["ku"][ray_rows, q]
            t = lam * vd - local["kv"][ray_rows, q]
            footprint = _footprint(local["steps"][ray_rows, q], lam, nd, ud, vd)
        size = local["size"][q]
        win = (p >= 0) & (lam > NEAR_M) & (lam < best.depth) & (s >= 0) & (s <= size[:, 0])
        win &= (t >= 0) & (t <= size[:, 1])
        for buffer, value in zip(
            (best.plane, best.depth, best.s, best.t, best.footprint), (p, lam, s, t, footprint)
        ):
            buffer[win] = value[win]
    return best


def _distinct(candidates: np.ndarray) -> np.ndarray:
    """Rows of plane indices with repeats and -1 removed, left-aligned, padded with -1."""
    c = np.sort(candidates, axis=1)
    c[:, 1:][c[:, 1:] == c[:, :-1]] = -1
    c = -np.sort(-c, axis=1)  # valid indices first
    keep = (c >= 0).any(axis=0)
    return c[:, keep]


def _clip_near(quad: np.ndarray) -> np.ndarray:
    """Clip a camera-frame polygon (K, 3) to z >= NEAR_M (Sutherland-Hodgman, one plane)."""
    out = []
    for a, b in zip(quad, np.roll(quad, -1, axis=0)):
        a_in, b_in = a[2] >= NEAR_M, b[2] >= NEAR_M
        if a_in:
            out.append(a)
        if a_in != b_in:
            out.append(a + (b - a) * (NEAR_M - a[2]) / (b[2] - a[2]))
    return np.array(out).reshape(-1, 3)


def _lookup(image: np.ndarray, x: np.ndarray, y: np.ndarray, level: int, wrap: bool) -> np.ndarray:
    """Bilinear samples of mip ``level`` at level-0 texel coordinates (x, y), (N,) -> (N,)."""
    n = len(x)
    h, w = image.shape
    x, y = x / 2**level, y / 2**level  # cv2.pyrDown puts texel 2j of a level at j of the next
    if wrap:
        x, y = np.mod(x, w), np.mod(y, h)
    cols = 1024  # cv2.remap wants maps narrower than 32767: fold the list into rows
    rows = -(-n // cols)
    map_x = np.zeros(rows * cols, np.float32)
    map_y = np.zeros(rows * cols, np.float32)
    map_x[:n], map_y[:n] = x, y
    border = cv2.BORDER_WRAP if wrap else cv2.BORDER_REPLICATE
    maps = map_x.reshape(rows, cols), map_y.reshape(rows, cols)
    sampled = cv2.remap(image, *maps, cv2.INTER_LINEAR, borderMode=border)
    return sampled.ravel()[:n]


def _boundary(plane: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels whose 4-neighbourhood sees another surface (or sky)."""
    edge = np.zeros(plane.shape, bool)
    diff_x = plane[:, 1:] != plane[:, :-1]
    diff_y = plane[1:, :] != plane[:-1, :]
    edge[:, 1:] |= diff_x
    edge[:, :-1] |= diff_x
    edge[1:, :] |= diff_y
    edge[:-1, :] |= diff_y
    return edge


def _neighbour_planes(plane: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(M, 9) planes seen at the 3x3 pixel centres around each (row, col): a sub-ray's candidates."""
    padded = np.pad(plane, 1, mode="edge")
    return np.stack(
        [padded[rows + 1 + dy, cols + 1 + dx] for dy in (-1, 0, 1) for dx in (-1, 0, 1)], 1
    )
