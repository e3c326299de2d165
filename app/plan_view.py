"""The plan in the 3D view: the flow lifted into 3D, the lifted object path with the skill prior
φ beside it, and the end-effector path.

The lifted keypoints of every flow frame are sent once per lifting, each frame its own point
cloud; playing the flow toggles which one is visible (viser's animation pattern). The paths
are line segments, replaced when the lifting or the motion changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import viser

from app.image_view import track_colours

__all__ = ["PlanView", "LiftGlyphs", "COMPARISON_COLOURS", "PATH_COLOURS", "PATH_LABELS", "PATH_WIDTH_PX"]

PATH_WIDTH_PX = {"lifted": 9.0, "prior": 7.0, "tcp": 6.0}
"""Screen-space width of each path: thick enough to read against the robot in software WebGL."""
PATH_LABELS = {"lifted": "lifted path", "prior": "prior φ", "tcp": "end-effector"}
"""The 3D view's legend: each path's name, at its end."""

PATH_COLOURS = {
    "lifted": (255, 120, 30),  # the object's lifted centroid path
    "prior": (40, 170, 255),  # the aligned skill prior φ
    "tcp": (60, 200, 90),  # the end-effector path
}
"""RGB of each path, shared with the legend in the panel."""
COMPARISON_COLOURS = ((230, 60, 160), (120, 90, 230))
"""RGB of the first and second plan's object path in a side-by-side comparison."""


@dataclass(frozen=True)
class LiftGlyphs:
    """What the 3D view draws for one lifting.

    Attributes:
        points_base_m: (T, N, 3) the target's keypoints moved by the lifted motion per frame.
        centroid_base_m: (T, 3) the lifted centroid path. prior_base_m: (T, 3) φ, or None.
    """

    points_base_m: np.ndarray
    centroid_base_m: np.ndarray
    prior_base_m: np.ndarray | None

    @classmethod
    def from_lifting(
        cls,
        points0_base_m: np.ndarray,
        T_base_rel: np.ndarray,
        centroid_base_m: np.ndarray,
        prior_base_m: np.ndarray | None,
    ) -> "LiftGlyphs":
        """From the first-frame points (N, 3; NaN at depth holes) and T_{1→t} (T, 4, 4), base frame."""
        p = np.asarray(points0_base_m, np.float64)
        p = p[np.all(np.isfinite(p), axis=1)]
        pts = np.einsum("tij,nj->tni", T_base_rel[:, :3, :3], p) + T_base_rel[:, None, :3, 3]
        prior = None if prior_base_m is None or not np.all(np.isfinite(prior_base_m)) else np.asarray(prior_base_m)
        return cls(pts, np.asarray(centroid_base_m, np.float64), prior)


def _polyline(points: np.ndarray) -> np.ndarray:
    """(K, 3) → (K-1, 2, 3) segments."""
    p = np.asarray(points, np.float32)
    return np.stack([p[:-1], p[1:]], axis=1)


class PlanView:
    """One tab's plan glyphs in its scene, under ``root``."""

    def __init__(self, scene: viser.SceneApi, root: str = "/plan") -> None:
        self.scene = scene
        self.root = root
        self._lift_root: viser.FrameHandle | None = None
        self._frames: list[viser.PointCloudHandle] = []
        self._tcp: viser.LineSegmentsHandle | None = None
        self._tcp_label: viser.LabelHandle | None = None
        self._compare_root: viser.FrameHandle | None = None
        self._frame = 0

    @property
    def n_frames(self) -> int:
        return len(self._frames)

    def show_lifting(self, g: LiftGlyphs, frame: int | None = None) -> None:
        """Replace the lifting's glyphs: per-frame point clouds (one visible), the keypoints'
        3D tracks, the lifted centroid path and the prior."""
        if self._lift_root is not None:
            self._lift_root.remove()
        T, N = g.points_base_m.shape[:2]
        self._frame = min(self._frame if frame is None else frame, T - 1)
        self._lift_root = self.scene.add_frame(f"{self.root}/lift", show_axes=False)
        colours = track_colours(N)
        self._frames = [
            self.scene.add_point_cloud(
                f"{self.root}/lift/points/t{t:02d}",
                g.points_base_m[t].astype(np.float32),
                colours,
                point_size=0.006,
                point_shape="circle",
                visible=t == self._frame,
            )
            for t in range(T)
        ]
        if T > 1 and N:
            segs = np.stack([g.points_base_m[:-1], g.points_base_m[1:]], axis=2).reshape(-1, 2, 3)  # (T-1)·N
            cols = np.repeat(np.tile(colours[None], (T - 1, 1, 1)).reshape(-1, 1, 3), 2, axis=1)
            self.scene.add_line_segments(
                f"{self.root}/lift/tracks", segs.astype(np.float32), cols, thickness=1.5, thickness_units="screen"
            )
            self.scene.add_line_segments(
                f"{self.root}/lift/centroid",
                _polyline(g.centroid_base_m),
                PATH_COLOURS["lifted"],
                thickness=PATH_WIDTH_PX["lifted"],
                thickness_units="screen",
            )
            self._label("lift/centroid_label", "lifted", g.centroid_base_m[-1])
            if g.prior_base_m is not None:
                self.scene.add_line_segments(
                    f"{self.root}/lift/prior",
                    _polyline(g.prior_base_m),
                    PATH_COLOURS["prior"],
                    thickness=PATH_WIDTH_PX["prior"],
                    thickness_units="screen",
                )
                self._label("lift/prior_label", "prior", g.prior_base_m[-1])
                self.scene.add_point_cloud(
                    f"{self.root}/lift/prior_end",
                    g.prior_base_m[-1:].astype(np.float32),
                    PATH_COLOURS["prior"],
                    point_size=0.016,
                    point_shape="circle",
                )

    def show_frame(self, t: int) -> None:
        """Show the lifted keypoints of flow frame ``t`` (toggles visibility; nothing is resent)."""
        if not self._frames:
            return
        t = int(np.clip(t, 0, len(self._frames) - 1))
        if t != self._frame:
            self._frames[self._frame].visible = False
            self._frames[t].visible = True
            self._frame = t

    def show_tcp_path(self, T_base_tcp: np.ndarray | None, every: int = 5) -> None:
        """Replace the end-effector path ((K, 4, 4) TCP poses per tick; None: remove it)."""
        if self._tcp is not None:
            self._tcp.remove()
            self._tcp_label.remove()
            self._tcp = self._tcp_label = None
        if T_base_tcp is None or len(T_base_tcp) < 2:
            return
        p = np.asarray(T_base_tcp)[::every, :3, 3]
        p = np.concatenate([p, np.asarray(T_base_tcp)[-1:, :3, 3]])
        self._tcp = self.scene.add_line_segments(
            f"{self.root}/tcp",
            _polyline(p),
            PATH_COLOURS["tcp"],
            thickness=PATH_WIDTH_PX["tcp"],
            thickness_units="screen",
        )
        self._tcp_label = self._label("tcp_label", "tcp", p[-1])

    def _label(self, name: str, path: str, at_base_m: np.ndarray) -> viser.LabelHandle:
        """The legend of ``path``: its name at ``at_base_m`` (3,), drawn over the robot."""
        return self.scene.add_label(
            f"{self.root}/{name}",
            PATH_LABELS[path],
            position=tuple(float(v) for v in at_base_m),
            depth_test=False,
            anchor="bottom-left",
        )

    def show_comparison(self, paths: list[tuple[str, np.ndarray]]) -> None:
        """Replace the side-by-side paths: each (label, (T, 3) lifted object path, base frame m),
        in :data:`COMPARISON_COLOURS`, labelled at its end; [] removes them."""
        if self._compare_root is not None:
            self._compare_root.remove()
            self._compare_root = None
        if not paths:
            return
        self._compare_root = self.scene.add_frame(f"{self.root}/compare", show_axes=False)
        for k, (label, path) in enumerate(paths):
            p = np.asarray(path, np.float64)
            self.scene.add_line_segments(
                f"{self.root}/compare/path{k}",
                _polyline(p),
                COMPARISON_COLOURS[k % len(COMPARISON_COLOURS)],
                thickness=PATH_WIDTH_PX["lifted"],
                thickness_units="screen",
            )
            self.scene.add_label(
                f"{self.root}/compare/label{k}",
                f"plan {label}",
                position=tuple(float(v) for v in p[-1]),
                depth_test=False,
                anchor="top-left",
            )

    def clear(self) -> None:
        self.show_comparison([])
        if self._lift_root is not None:
            self._lift_root.remove()
        self._lift_root = None
        self._frames = []
        self.show_tcp_path(None)
