"""The table-top workcell: robot, table, lights and the fixed third-person RGB-D camera.

World frame = robot base frame: the robot's base sits at the origin on the table top
(z = 0), x points away from the robot over the table, z up. The camera stands in front of
the table at an elevated frontal angle looking back at the robot, as in the paper.

MuJoCo cameras look down −z with y up; OpenCV cameras look down +z with y down. The one
place that converts between them is :func:`camera_pose`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from robot.robots import robot_assets, robot_config, robot_urdf

__all__ = ["WorkcellConfig", "CameraConfig", "build_workcell", "camera_pose", "camera_intrinsics"]

TABLE_TOP_Z_M = 0.0
TABLE_HALF_M = (0.55, 0.7, 0.02)  # half extents of the table slab, metres
TABLE_CENTER_X_M = 0.45


@dataclass(frozen=True)
class CameraConfig:
    """The fixed RGB-D camera.

    Attributes:
        eye_m: (3,) camera position in the base frame, metres.
        target_m: (3,) point the optical axis passes through, base frame, metres.
        fovy_deg: vertical field of view, degrees.
    """

    eye_m: tuple[float, float, float] = (1.2, 0.0, 0.78)
    target_m: tuple[float, float, float] = (0.45, 0.0, 0.0)
    fovy_deg: float = 45.0

    def __post_init__(self) -> None:
        if not 10.0 <= self.fovy_deg <= 120.0:
            raise ValueError(f"fovy_deg must lie in [10, 120], got {self.fovy_deg}")
        if np.allclose(self.eye_m, self.target_m):
            raise ValueError("camera eye_m and target_m coincide")


@dataclass(frozen=True)
class WorkcellConfig:
    """Everything about the workcell that is not a task object.

    Attributes:
        robot: ``"panda"`` or ``"ur10"``.
        camera: the fixed RGB-D camera.
        table_rgba: table-top colour.
        table_texture: ``None`` for a plain table, else ``"checker"``, ``"grain"`` or ``"noise"``
            (background variant only).
        light_diffuse: (3,) key-light colour × intensity.
        light_pos_m: (3,) key-light position, metres.
        shadow_size: shadow-map size; rendering cost grows with it (512 ≈ 28 ms per 128² frame).
    """

    robot: str = "panda"
    camera: CameraConfig = field(default_factory=CameraConfig)
    table_rgba: tuple[float, float, float, float] = (0.62, 0.55, 0.47, 1.0)
    table_texture: str | None = None
    texture_rgb2: tuple[float, float, float] = (0.3, 0.3, 0.3)
    light_diffuse: tuple[float, float, float] = (0.75, 0.75, 0.75)
    light_pos_m: tuple[float, float, float] = (0.6, 0.3, 2.0)
    ambient: tuple[float, float, float] = (0.3, 0.3, 0.3)
    shadow_size: int = 512

    def __post_init__(self) -> None:
        robot_config(self.robot)
        if self.table_texture not in (None, "checker", "grain", "noise"):
            raise ValueError(f"table_texture must be None, 'checker', 'grain' or 'noise', got {self.table_texture!r}")


def look_at_axes(eye: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Right, up and forward unit vectors of a camera at ``eye`` looking at ``target`` (z-up world)."""
    forward = target - eye
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, np.array([0.0, 0.0, 1.0]))
    right = right / np.linalg.norm(right)
    up = np.cross(right, forward)
    return right, up, forward


def camera_pose(cfg: CameraConfig) -> np.ndarray:
    """T_base_cam: (4, 4) float64 mapping OpenCV camera-frame points into the base frame."""
    eye = np.asarray(cfg.eye_m, dtype=np.float64)
    right, up, forward = look_at_axes(eye, np.asarray(cfg.target_m, dtype=np.float64))
    T = np.eye(4)
    T[:3, 0] = right  # OpenCV x: right
    T[:3, 1] = -up  # OpenCV y: down
    T[:3, 2] = forward  # OpenCV z: forward
    T[:3, 3] = eye
    return T


def camera_intrinsics(cfg: CameraConfig, width_px: int, height_px: int) -> np.ndarray:
    """K: (3, 3) float64 pinhole intrinsics of MuJoCo's camera rendered at width × height.

    MuJoCo's ``fovy`` spans the image height; pixels are square; the principal point is the
    image centre (pixel centres at integer + 0.5 in OpenCV's convention).
    """
    f_px = 0.5 * height_px / np.tan(np.deg2rad(cfg.fovy_deg) / 2.0)
    return np.array([[f_px, 0.0, width_px / 2.0], [0.0, f_px, height_px / 2.0], [0.0, 0.0, 1.0]])


def _add_table_material(spec: mujoco.MjSpec, cfg: WorkcellConfig) -> str:
    if cfg.table_texture is None:
        spec.add_material(name="table_mat", rgba=list(cfg.table_rgba), specular=0.1)
        return "table_mat"
    builtin = {
        "checker": mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        "grain": mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        "noise": mujoco.mjtBuiltin.mjBUILTIN_FLAT,
    }[cfg.table_texture]
    tex = spec.add_texture(
        name="table_tex", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=builtin, width=128, height=128
    )
    tex.rgb1 = list(cfg.table_rgba[:3])
    tex.rgb2 = list(cfg.texture_rgb2)
    if cfg.table_texture == "noise":
        tex.mark = mujoco.mjtMark.mjMARK_RANDOM
        tex.random = 0.25
        tex.markrgb = list(cfg.texture_rgb2)
    mat = spec.add_material(name="table_mat", specular=0.1)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "table_tex"
    mat.texrepeat = [6, 6]
    return "table_mat"


def robot_spec(robot: str) -> mujoco.MjSpec:
    """MjSpec of robot ``robot`` at the origin with the settings that make it grasp physically.

    Settings (DESIGN.md, probe 20/20 lifts): armature 0.1, damping 1 on the arm; gravity
    compensation on every robot body; arm position actuators with kv = kp/10; one finger
    position actuator (kp 1000, kv 30, ±70 N), the URDF's mimic becoming (in MuJoCo's
    importer) a joint equality;
    friction 1, condim 4 on the fingers.
    """
    cfg = robot_config(robot)
    spec = mujoco.MjSpec.from_string(robot_urdf(robot), assets=robot_assets(robot))
    # The URDF importer discards visual-only elements (and with them materials and the
    # markers the tasks add later); the .dae visuals are already gone with the URDF.
    spec.compiler.discardvisual = False
    for body in spec.bodies:
        body.gravcomp = 1.0
    for joint in spec.joints:
        if joint.name in cfg.arm_joints:
            joint.armature = cfg.armature
            joint.damping = np.array([1.0, 0.0, 0.0]) if np.ndim(joint.damping) else 1.0
        elif joint.name in cfg.finger_joints:
            joint.armature = 0.01
    for geom in spec.geoms:
        # contype 2 / conaffinity 1: the robot touches everything else (contype 1 by default)
        # but never itself; its collision meshes overlap at folded wrist poses.
        geom.contype = 2
        geom.conaffinity = 1
        geom.friction = [1.0, 0.005, 0.0001]
        if geom.parent.name in ("panda_leftfinger", "panda_rightfinger"):
            geom.condim = 4
            geom.priority = 1
        geom.rgba = [0.92, 0.92, 0.94, 1.0] if "finger" not in geom.parent.name else [0.2, 0.2, 0.22, 1.0]
    for name, kp in zip(cfg.arm_joints, cfg.kp):
        act = spec.add_actuator(name=f"act_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        lo, hi = spec.joint(name).range
        act.set_to_position(kp=kp, kv=kp / 10.0)
        act.ctrlrange = [lo, hi]
        act.ctrllimited = 1
    act = spec.add_actuator(name="act_gripper", target=cfg.finger_joints[0], trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.set_to_position(kp=1000.0, kv=30.0)
    act.ctrlrange = [0.0, cfg.finger_open_m]
    act.ctrllimited = 1
    act.forcerange = [-70.0, 70.0]
    act.forcelimited = 1
    spec.add_exclude(bodyname1="panda_hand", bodyname2="panda_leftfinger")
    spec.add_exclude(bodyname1="panda_hand", bodyname2="panda_rightfinger")
    return spec


def build_workcell(cfg: WorkcellConfig) -> mujoco.MjSpec:
    """A fresh MjSpec with the robot, physics options, table, lights and camera ``front``."""
    spec = robot_spec(cfg.robot)
    spec.modelname = "sadiff_workcell"
    spec.option.timestep = 0.002
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    spec.visual.quality.shadowsize = cfg.shadow_size
    spec.visual.headlight.ambient = list(cfg.ambient)
    spec.visual.headlight.diffuse = [0.25, 0.25, 0.25]
    spec.visual.map.znear = 0.01
    spec.visual.global_.offwidth = 1280
    spec.visual.global_.offheight = 960
    spec.stat.center = [0.45, 0.0, 0.2]
    spec.stat.extent = 1.5

    world = spec.worldbody
    mat = _add_table_material(spec, cfg)
    spec.add_material(name="floor_mat", rgba=[0.32, 0.34, 0.36, 1.0])
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[3.0, 3.0, 0.1],
        pos=[0.0, 0.0, -0.75],
        material="floor_mat",
    )
    world.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=list(TABLE_HALF_M),
        pos=[TABLE_CENTER_X_M - 0.25, 0.0, TABLE_TOP_Z_M - TABLE_HALF_M[2]],
        material=mat,
        friction=[0.6, 0.005, 0.0001],
    )
    world.add_light(
        name="key",
        pos=list(cfg.light_pos_m),
        dir=list(-np.asarray(cfg.light_pos_m) / np.linalg.norm(cfg.light_pos_m)),
        diffuse=list(cfg.light_diffuse),
        specular=[0.2, 0.2, 0.2],
        castshadow=True,
    )
    world.add_light(
        name="fill", pos=[1.5, -1.0, 1.5], dir=[-0.6, 0.4, -0.6], diffuse=[0.25, 0.25, 0.25], castshadow=False
    )

    cam = world.add_camera(name="front", pos=list(cfg.camera.eye_m), fovy=cfg.camera.fovy_deg)
    right, up, _ = look_at_axes(np.asarray(cfg.camera.eye_m, float), np.asarray(cfg.camera.target_m, float))
    cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
    cam.alt.xyaxes = list(right) + list(up)
    return spec
