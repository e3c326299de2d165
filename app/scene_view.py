"""The 3D view: MuJoCo geometry as viser meshes, the camera frustum, detections as wireframe boxes.

Every geom (box, cylinder, sphere, ellipsoid, capsule, plane, mesh — the robot's collision
STLs live in ``model.mesh_vert`` / ``mesh_face``) becomes a trimesh in its body's frame once
per episode; the geoms of one body that share a colour are merged and sent as one mesh under
a per-body frame. Afterwards only the body frames move (poses from ``data.xpos`` /
``data.xquat``): meshes are never resent.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh
import viser
import viser.transforms as vtf

from app.image_view import colour_of

__all__ = ["BodyMesh", "geom_trimesh", "body_meshes", "SceneView", "DetectionGlyph"]

_G = mujoco.mjtGeom
_DEFAULT_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)
_SMOOTH_TYPES = {int(_G.mjGEOM_SPHERE), int(_G.mjGEOM_ELLIPSOID), int(_G.mjGEOM_CAPSULE), int(_G.mjGEOM_MESH)}
_HIDDEN_GROUP = 3  # MuJoCo's viewers hide geom groups ≥ 3 by default; so do we.
_INFINITE_PLANE_HALF_M = 3.0


@dataclass(frozen=True)
class BodyMesh:
    """Merged geometry of one body in one colour.

    Attributes:
        body_id: MuJoCo body id.
        vertices: (V, 3) float32, body frame, metres.
        faces: (F, 3) int32 vertex indices.
        rgba: (4,) float colour in [0, 1].
        smooth: whether to shade smoothly (curved and mesh geoms) or flat (boxes, cylinders).
    """

    body_id: int
    vertices: np.ndarray
    faces: np.ndarray
    rgba: tuple[float, float, float, float]
    smooth: bool


def geom_rgba(model: mujoco.MjModel, g: int) -> np.ndarray:
    """(4,) colour of geom ``g`` as MuJoCo draws it (a material's colour unless the geom sets its own)."""
    rgba = np.asarray(model.geom_rgba[g], dtype=np.float32)
    mat = int(model.geom_matid[g])
    if mat >= 0 and np.allclose(rgba, _DEFAULT_RGBA):
        rgba = np.asarray(model.mat_rgba[mat], dtype=np.float32)
    return rgba


def geom_trimesh(model: mujoco.MjModel, g: int) -> trimesh.Trimesh | None:
    """Geom ``g`` as a triangle mesh in its body's frame, or None for types not drawn (height fields, SDFs)."""
    gtype = int(model.geom_type[g])
    size = np.asarray(model.geom_size[g], dtype=np.float64)
    if gtype == _G.mjGEOM_BOX:
        mesh = trimesh.creation.box(extents=2 * size)
    elif gtype == _G.mjGEOM_CYLINDER:
        mesh = trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=24)
    elif gtype == _G.mjGEOM_SPHERE:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    elif gtype == _G.mjGEOM_ELLIPSOID:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        mesh.apply_scale(size)
    elif gtype == _G.mjGEOM_CAPSULE:
        mesh = trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=[12, 12])
    elif gtype == _G.mjGEOM_PLANE:
        hx = size[0] if size[0] > 0 else _INFINITE_PLANE_HALF_M
        hy = size[1] if size[1] > 0 else _INFINITE_PLANE_HALF_M
        v = np.array([[-hx, -hy, 0], [hx, -hy, 0], [hx, hy, 0], [-hx, hy, 0]], dtype=np.float64)
        mesh = trimesh.Trimesh(v, np.array([[0, 1, 2], [0, 2, 3]]), process=False)
    elif gtype == _G.mjGEOM_MESH:
        m = int(model.geom_dataid[g])
        va, nv = int(model.mesh_vertadr[m]), int(model.mesh_vertnum[m])
        fa, nf = int(model.mesh_faceadr[m]), int(model.mesh_facenum[m])
        # Compiled mesh vertices are already in the geom's frame (MuJoCo re-centres meshes).
        mesh = trimesh.Trimesh(
            model.mesh_vert[va : va + nv].astype(np.float64), model.mesh_face[fa : fa + nf], process=False
        )
    else:
        return None
    T = np.eye(4)
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(model.geom_quat[g], dtype=np.float64))
    T[:3, :3] = R.reshape(3, 3)
    T[:3, 3] = model.geom_pos[g]
    mesh.apply_transform(T)
    return mesh


def body_meshes(model: mujoco.MjModel) -> list[BodyMesh]:
    """Every visible geom of ``model``, merged per (body, colour, shading)."""
    groups: dict[tuple[int, tuple[float, ...], bool], list[trimesh.Trimesh]] = {}
    for g in range(model.ngeom):
        rgba = geom_rgba(model, g)
        if rgba[3] <= 0.0 or int(model.geom_group[g]) >= _HIDDEN_GROUP:
            continue
        mesh = geom_trimesh(model, g)
        if mesh is None:
            continue
        key = (
            int(model.geom_bodyid[g]),
            tuple(round(float(c), 3) for c in rgba),
            int(model.geom_type[g]) in _SMOOTH_TYPES,
        )
        groups.setdefault(key, []).append(mesh)
    out = []
    for (body, rgba, smooth), meshes in groups.items():
        merged = trimesh.util.concatenate(meshes) if len(meshes) > 1 else meshes[0]
        out.append(BodyMesh(body, np.asarray(merged.vertices, np.float32), np.asarray(merged.faces, np.int32),
                            rgba, smooth))  # fmt: skip
    return out


@dataclass(frozen=True)
class DetectionGlyph:
    """What the 3D view draws for one detection.

    Attributes:
        label: text beside the box.
        lo_m, hi_m: (3,) corners of the axis-aligned box in the base frame, metres.
        points_m: (N, 3) observed points it came from, base frame.
    """

    label: str
    lo_m: np.ndarray
    hi_m: np.ndarray
    points_m: np.ndarray


class SceneView:
    """The episode in a viser scene (one tab's ``client.scene`` or the shared ``server.scene``).

    Args:
        scene: where to draw.
        root: scene-tree path everything of the episode lives under.
    """

    def __init__(self, scene: viser.SceneApi, root: str = "/episode") -> None:
        self.scene = scene
        self.root = root
        self._root_handle: viser.FrameHandle | None = None
        self._frames: dict[int, viser.FrameHandle] = {}
        self._frustum: viser.CameraFrustumHandle | None = None
        self._detections: viser.FrameHandle | None = None
        self.mesh_count = 0

    def show_episode(
        self, model: mujoco.MjModel, data: mujoco.MjData, K: np.ndarray, T_base_cam: np.ndarray, image: np.ndarray
    ) -> None:
        """Replace the shown episode: meshes once, per-body frames, the camera with its image.

        Args:
            K: (3, 3) intrinsics of ``image``; T_base_cam: (4, 4) camera pose (OpenCV axes).
            image: (H, W, 3) uint8 camera image shown on the frustum.
        """
        self.clear()
        self._root_handle = self.scene.add_frame(self.root, show_axes=False)
        meshes = body_meshes(model)
        for body in sorted({m.body_id for m in meshes}):
            name = model.body(body).name or f"body{body}"
            self._frames[body] = self.scene.add_frame(f"{self.root}/bodies/{body:03d}_{_safe(name)}", show_axes=False)
        counts: dict[int, int] = {}
        for m in meshes:
            k = counts[m.body_id] = counts.get(m.body_id, -1) + 1
            frame = self._frames[m.body_id]
            self.scene.add_mesh_simple(
                f"{frame.name}/mesh{k}",
                m.vertices,
                m.faces,
                color=tuple(int(round(255 * c)) for c in m.rgba[:3]),
                opacity=None if m.rgba[3] >= 1.0 else float(m.rgba[3]),
                flat_shading=not m.smooth,
                side="double",
            )
        self.mesh_count = len(meshes)
        self.update_poses(data)
        self._add_frustum(K, T_base_cam, image)

    def show_observation(
        self, xyz_base_m: np.ndarray, rgb: np.ndarray, K: np.ndarray, T_base_cam: np.ndarray, image: np.ndarray
    ) -> None:
        """Replace the shown scene with an observation of one's own: its depth as a coloured
        point cloud (sent once) and the camera with its image.

        Args:
            xyz_base_m: (N, 3) back-projected depth points, base frame; rgb: (N, 3) uint8 their colours.
        """
        self.clear()
        self._root_handle = self.scene.add_frame(self.root, show_axes=False)
        self.scene.add_point_cloud(
            f"{self.root}/depth", np.asarray(xyz_base_m, np.float32), colors=rgb, point_size=0.005, point_shape="square"
        )
        self._add_frustum(K, T_base_cam, image)

    def _add_frustum(self, K: np.ndarray, T_base_cam: np.ndarray, image: np.ndarray) -> None:
        h, w = image.shape[:2]
        fov_rad = 2.0 * np.arctan2(h / 2.0, K[1, 1])
        self._frustum = self.scene.add_camera_frustum(
            f"{self.root}/camera",
            fov=float(fov_rad),
            aspect=w / h,
            scale=0.12,
            thickness=0.004,
            color=(60, 60, 70),
            image=image,
            wxyz=vtf.SO3.from_matrix(T_base_cam[:3, :3]).wxyz,
            position=T_base_cam[:3, 3],
        )

    def update_poses(self, data: mujoco.MjData) -> None:
        """Move every body frame to its simulated pose (no geometry is sent)."""
        for body, frame in self._frames.items():
            frame.position = np.asarray(data.xpos[body], dtype=np.float64)
            frame.wxyz = np.asarray(data.xquat[body], dtype=np.float64)

    def show_body_poses(self, poses: np.ndarray) -> None:
        """Move every body frame to ``poses`` (nbody, 7): position (m) and quaternion (w, x, y, z)
        per MuJoCo body id, as :func:`scenes.execute.execute` records them."""
        for body, frame in self._frames.items():
            frame.position = np.asarray(poses[body, :3], dtype=np.float64)
            frame.wxyz = np.asarray(poses[body, 3:], dtype=np.float64)

    def set_camera_image(self, image: np.ndarray) -> None:
        """Show ``image`` (H, W, 3) uint8 on the camera frustum (once per detection, not in a loop)."""
        if self._frustum is not None:
            self._frustum.image = image

    def show_detections(self, glyphs: Sequence[DetectionGlyph]) -> None:
        """Replace the detection boxes: a wireframe box, a label and the observed points for each."""
        if self._detections is not None:
            self._detections.remove()
            self._detections = None
        if self._root_handle is None:
            return
        self._detections = self.scene.add_frame(f"{self.root}/detections", show_axes=False)
        for i, g in enumerate(glyphs):
            colour = colour_of(i)
            base = f"{self.root}/detections/d{i}"
            centre = (np.asarray(g.lo_m) + np.asarray(g.hi_m)) / 2.0
            dims = np.maximum(np.asarray(g.hi_m) - np.asarray(g.lo_m), 0.004)
            self.scene.add_box(
                f"{base}",
                color=colour,
                dimensions=dims,
                wireframe=True,
                position=centre,
                cast_shadow=False,
                receive_shadow=False,
            )
            self.scene.add_label(
                f"{base}/label",
                g.label,
                position=(0.0, 0.0, dims[2] / 2 + 0.015),
                anchor="bottom-center",
                font_screen_scale=0.9,
            )
            if len(g.points_m):
                self.scene.add_point_cloud(
                    f"{base}/points",
                    np.asarray(g.points_m) - centre,
                    colors=colour,
                    point_size=0.004,
                    point_shape="circle",
                )

    def clear(self) -> None:
        if self._root_handle is not None:
            self._root_handle.remove()
        self._root_handle = None
        self._frames = {}
        self._frustum = None
        self._detections = None
        self.mesh_count = 0


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in name)
