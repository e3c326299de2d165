"""What a robot can tell about an object from its depth points: centre, extent, axes, top.

Every primitive (:mod:`sadiff_core.actions.primitives`) decides its grasp or contact from these
numbers, measured on the observed points of the detection — never from the simulator's poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ObjectGeometry", "GeometryError"]


class GeometryError(ValueError):
    """Too few observed points to measure an object."""


@dataclass(frozen=True)
class ObjectGeometry:
    """An object measured from its observed points (base frame, metres).

    Attributes:
        points_base_m: (N, 3) the points. centre_base_m: (3,) the middle of the trimmed
            extent along the horizontal principal axes, at mid-height between ``bottom_z_m``
            and ``top_z_m``. major_axis, minor_axis: (3,) horizontal unit axes (major the
            longer). half_major_m, half_minor_m: half extents along them. top_z_m, bottom_z_m:
            trimmed highest and lowest point heights.
    """

    points_base_m: np.ndarray
    centre_base_m: np.ndarray
    major_axis: np.ndarray
    minor_axis: np.ndarray
    half_major_m: float
    half_minor_m: float
    top_z_m: float
    bottom_z_m: float

    @property
    def height_m(self) -> float:
        return self.top_z_m - self.bottom_z_m

    @property
    def yaw_major_rad(self) -> float:
        return float(np.arctan2(self.major_axis[1], self.major_axis[0]))

    def reach_m(self, direction: np.ndarray) -> float:
        """How far the points reach from the centre along horizontal ``direction`` (98th percentile)."""
        d = np.asarray(direction, float).copy()
        d[2] = 0.0
        d /= max(np.linalg.norm(d), 1e-12)
        return float(np.percentile((self.points_base_m - self.centre_base_m) @ d, 98))

    @property
    def footprint_fill(self) -> float:
        """The points' horizontal convex hull over its bounding rectangle along the axes: about 1
        for a box, π/4 ≈ 0.79 for a disc or a ball (whatever part of it the camera sees)."""
        from scipy.spatial import ConvexHull, QhullError

        xy = self.points_base_m[:, :2]
        try:
            hull = ConvexHull(xy)
        except QhullError:  # collinear points: no area
            return 0.0
        corners = xy[hull.vertices]
        spans = [np.ptp(corners @ axis[:2]) for axis in (self.major_axis, self.minor_axis)]
        return float(hull.volume / max(spans[0] * spans[1], 1e-12))  # a 2-D hull's "volume" is its area

    def sphere_fit(self) -> tuple[np.ndarray, float, float]:
        """The least-squares sphere through the points: (centre (3,), radius, rms distance off it), metres.

        The camera sees a ball's upper front only, so the middle of the points' extent lies about
        a centimetre above and in front of its centre; the sphere through them finds it. (The
        algebraic fit: |p|² = 2 p·c + (r² − |c|²) is linear in c and r² − |c|².)
        """
        p = self.points_base_m
        A = np.c_[2.0 * p, np.ones(len(p))]
        sol, *_ = np.linalg.lstsq(A, np.einsum("ij,ij->i", p, p), rcond=None)
        centre = sol[:3]
        radius = float(np.sqrt(max(sol[3] + centre @ centre, 0.0)))
        rms = float(np.sqrt(np.mean((np.linalg.norm(p - centre, axis=1) - radius) ** 2)))
        return centre, radius, rms

    @classmethod
    def from_points(cls, points_base_m: np.ndarray, min_points: int = 8, trim_pct: float = 2.0) -> "ObjectGeometry":
        """Measure ``points_base_m`` (N, 3); percentiles ``trim_pct`` … 100 − ``trim_pct`` bound the extents."""
        p = np.asarray(points_base_m, np.float64)
        p = p[np.all(np.isfinite(p), axis=1)]
        if len(p) < min_points:
            raise GeometryError(
                f"only {len(p)} observed points on the object (need ≥ {min_points}): "
                "is it hidden, or outside the camera's view?"
            )
        xy = p[:, :2] - p[:, :2].mean(0)
        evals, evecs = np.linalg.eigh(xy.T @ xy / len(xy))
        major = np.r_[evecs[:, 1], 0.0]
        minor = np.r_[evecs[:, 0], 0.0]
        lo_a, hi_a = np.percentile(p @ major, [trim_pct, 100 - trim_pct])
        lo_b, hi_b = np.percentile(p @ minor, [trim_pct, 100 - trim_pct])
        lo_z, hi_z = np.percentile(p[:, 2], [trim_pct, 100 - trim_pct])
        centre = major * 0.5 * (lo_a + hi_a) + minor * 0.5 * (lo_b + hi_b)
        centre[2] = 0.5 * (lo_z + hi_z)
        return cls(
            p, centre, major, minor, 0.5 * float(hi_a - lo_a), 0.5 * float(hi_b - lo_b), float(hi_z), float(lo_z)
        )
