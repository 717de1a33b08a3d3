"""A synthetic scene: textured rectangles in the world, each with a mipmapped texture.

World frame: metres, y points down (like the camera), so the ground is the plane y = +height.
A rectangle is a corner and two edge vectors; its texture is laid along the edges with texel
(0, 0) at the corner, ``texels_per_m`` texels per metre in both directions.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Texture:
    """A grey texture and its mip pyramid.

    Attributes:
        levels: mip levels, each (H_l, W_l) float32 grey 0..255; level l+1 is level l blurred
            and halved (``cv2.pyrDown``), so texel (x, y) of level l sits at (x/2, y/2) of l+1.
        wrap: True when the texture repeats beyond its edges (then its size is a power of 2).
    """

    levels: tuple[np.ndarray, ...]
    wrap: bool = False

    @staticmethod
    def from_image(image: np.ndarray, wrap: bool = False, min_size: int = 8) -> Texture:
        """Build the pyramid of ``image`` ((H, W) grey); periodic borders when ``wrap``."""
        level = np.ascontiguousarray(image, dtype=np.float32)
        levels = [level]
        while min(level.shape) >= 2 * min_size:
            if wrap:  # pad periodically so the halved texture still tiles without a seam
                padded = np.pad(level, 4, mode="wrap")
                level = cv2.pyrDown(padded)[2:-2, 2:-2]
            else:
                level = cv2.pyrDown(level, borderType=cv2.BORDER_REFLECT_101)
            levels.append(np.ascontiguousarray(level))
        return Texture(tuple(levels), wrap)


@dataclass(frozen=True)
class Plane:
    """A textured rectangle.

    Attributes:
        corner: (3,) world point (metres) of texel (0, 0).
        edge_u: (3,) world vector (metres) along the texture's columns (x); its length is the
            rectangle's width.
        edge_v: (3,) world vector along the texture's rows (y), orthogonal to ``edge_u``.
        texture: index into :attr:`Scene.textures`.
        texels_per_m: texture resolution on the plane.
        dense: True when the texture is dense/repetitive (foliage, tiles): the label that
            the ablations measure against.
    """

    corner: np.ndarray
    edge_u: np.ndarray
    edge_v: np.ndarray
    texture: int
    texels_per_m: float
    dense: bool = False

    @property
    def size_m(self) -> tuple[float, float]:
        return float(np.linalg.norm(self.edge_u)), float(np.linalg.norm(self.edge_v))

    @property
    def corners(self) -> np.ndarray:
        """(4, 3) world corners in order corner, +u, +u+v, +v."""
        c, u, v = self.corner, self.edge_u, self.edge_v
        return np.array([c, c + u, c + u + v, c + v], dtype=np.float64)


@dataclass(frozen=True)
class Scene:
    """Rectangles and their textures; rays that hit nothing see a smooth sky."""

    planes: tuple[Plane, ...]
    textures: tuple[Texture, ...]
    sky_grey: tuple[float, float] = (215.0, 175.0)  # at the horizon, straight up

    def plane_arrays(self) -> dict[str, np.ndarray]:
        """Stacked plane geometry: corner (P,3), unit u/v/normal (P,3), size (P,2), tpm (P,)."""
        corner = np.array([p.corner for p in self.planes], np.float64).reshape(-1, 3)
        size = np.array([p.size_m for p in self.planes], np.float64).reshape(-1, 2)
        unit_u = np.array([p.edge_u for p in self.planes], np.float64).reshape(-1, 3) / size[:, :1]
        unit_v = np.array([p.edge_v for p in self.planes], np.float64).reshape(-1, 3) / size[:, 1:]
        return {
            "corner": corner,
            "u": unit_u,
            "v": unit_v,
            "n": np.cross(unit_u, unit_v),
            "size": size,
            "tpm": np.array([p.texels_per_m for p in self.planes], np.float64),
        }


class SceneBuilder:
    """Collects textures and rectangles; :meth:`build` freezes them into a :class:`Scene`."""

    def __init__(self) -> None:
        self.planes: list[Plane] = []
        self.textures: list[Texture] = []

    def texture(self, image: np.ndarray, wrap: bool = False) -> int:
        """Add a texture image ((H, W) grey); returns its index."""
        self.textures.append(Texture.from_image(image, wrap))
        return len(self.textures) - 1

    def rect(
        self, corner, edge_u, edge_v, texture: int, texels_per_m: float, dense: bool = False
    ) -> Plane:
        """Add the rectangle ``corner + a*edge_u + b*edge_v`` for a, b in [0, 1]."""
        plane = Plane(
            np.asarray(corner, np.float64),
            np.asarray(edge_u, np.float64),
            np.asarray(edge_v, np.float64),
            texture,
            float(texels_per_m),
            dense,
        )
        self.planes.append(plane)
        return plane

    def build(self) -> Scene:
        return Scene(tuple(self.planes), tuple(self.textures))
