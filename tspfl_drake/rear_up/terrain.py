"""The ground and an optional step in the sagittal template's plane: clearances of points,
capsules and convex outlines to them, batched.

The template's frame has the back-foot centre (its pivot) at the origin, x forward, z up; the
3-D robot's back feet start at the world origin, so a world x is the template's x and a world
z is the template's z plus the foot radius. The ground is z = -foot_radius; a step is the box
x in [x_edge, x_edge + depth], z <= height - foot_radius.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tspfl_drake.robots.littledog_sagittal import sagittal_parameters


@dataclass(frozen=True)
class Terrain:
    """Ground, and a step if ``height`` > 0, in the template's frame (m).

    Attributes:
      ground_z: the ground's top.
      x_edge, height, depth: the step's near face, height above the ground and length in x
        (``height`` = 0: no step).
    """

    ground_z: float
    x_edge: float = 0.0
    height: float = 0.0
    depth: float = 0.0

    @classmethod
    def flat(cls) -> Terrain:
        return cls(ground_z=-sagittal_parameters().foot_radius)

    @classmethod
    def with_step(cls, height: float, x_edge: float, depth: float) -> Terrain:
        return cls(
            ground_z=-sagittal_parameters().foot_radius, x_edge=x_edge, height=height, depth=depth
        )

    @property
    def has_step(self) -> bool:
        return self.height > 0.0

    @property
    def top_z(self) -> float:
        """The step's top (the ground's if there is no step)."""
        return self.ground_z + self.height

    def surface_z(self, x: np.ndarray) -> np.ndarray:
        """Height of the surface under x: the step's top over the step, else the ground's."""
        x = np.asarray(x, dtype=float)
        if not self.has_step:
            return np.full_like(x, self.ground_z)
        over = (x >= self.x_edge) & (x <= self.x_edge + self.depth)
        return np.where(over, self.top_z, self.ground_z)

    def point_clearance(self, p: np.ndarray, radius: float = 0.0) -> np.ndarray:
        """Signed distance (m) from points ``p`` (..., 2) to the terrain, minus ``radius``:
        positive clear of it, negative inside (a sphere of that radius penetrates)."""
        p = np.asarray(p, dtype=float)
        x, z = p[..., 0], p[..., 1]
        d = z - self.ground_z
        if self.has_step:
            d = np.minimum(d, self._box_distance(x, z))
        return d - radius

    def segment_clearance(self, a: np.ndarray, b: np.ndarray, radius: float, samples: int = 5):
        """Least clearance (m) of capsules of ``radius`` from a to b ((..., 2) each), sampled at
        ``samples`` points along each axis (the terrain's corner is the only non-flat feature,
        so samples a fraction of a radius apart see it)."""
        s = np.linspace(0.0, 1.0, samples)
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        pts = a[..., None, :] + s[:, None] * (b - a)[..., None, :]
        return self.point_clearance(pts, radius).min(axis=-1)

    def polygon_clearance(self, poly: np.ndarray) -> np.ndarray:
        """Signed clearance (m) of convex polygons (B, N, 2) (vertices in order) to the terrain.

        Two convex sets that do not overlap are nearest at a vertex of one of them, so this is
        the least of the polygon's vertex clearances and of the step corner's signed distance
        to the polygon (the corner is the only terrain vertex a body can meet; negative when it
        is inside).
        """
        poly = np.asarray(poly, dtype=float)
        d = self.point_clearance(poly).min(axis=-1)
        if self.has_step:
            corner = np.array([self.x_edge, self.top_z])
            # The corner is no nearer to a polygon than to its bounding box: only polygons whose
            # box is nearer than their vertices' clearance need the exact test.
            # (Per coordinate: numpy reduces over the vertices' axis several times faster so.)
            x, z = poly[..., 0], poly[..., 1]
            gx = np.maximum(np.maximum(x.min(axis=-1) - corner[0], corner[0] - x.max(axis=-1)), 0.0)
            gz = np.maximum(np.maximum(z.min(axis=-1) - corner[1], corner[1] - z.max(axis=-1)), 0.0)
            near = np.sqrt(gx * gx + gz * gz)
            rows = near < d
            if rows.any():
                d = d.copy()
                d[rows] = np.minimum(d[rows], _point_polygon_distance(corner, poly[rows]))
        return d

    def _box_distance(self, x, z):
        """Signed distance from (x, z) to the step box (its bottom and far end are not
        reachable, so it is treated as infinitely deep and long)."""
        dx = self.x_edge - x  # > 0 in front of the near face
        dz = z - self.top_z  # > 0 above the top
        outside = np.hypot(np.maximum(dx, 0.0), np.maximum(dz, 0.0))
        inside = np.maximum(dx, dz)  # <= 0 inside: minus the depth to the nearest face
        return np.where((dx > 0) | (dz > 0), outside, inside)


def _point_polygon_distance(c: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Signed distance (B,) from the point c (2,) to convex polygons (B, N, 2): positive
    outside, minus the depth inside. Works for either vertex order."""
    a = poly
    b = np.roll(poly, -1, axis=-2)
    e = b - a
    w = c - a
    t = np.clip(np.sum(w * e, axis=-1) / np.maximum(np.sum(e * e, axis=-1), 1e-18), 0.0, 1.0)
    dist = np.linalg.norm(w - t[..., None] * e, axis=-1).min(axis=-1)
    cross = e[..., 0] * w[..., 1] - e[..., 1] * w[..., 0]
    inside = np.all(cross >= 0, axis=-1) | np.all(cross <= 0, axis=-1)
    return np.where(inside, -dist, dist)
