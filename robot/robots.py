"""Robot models from the PyPI package ``example-robot-data``.

One URDF string per robot feeds both MuJoCo (physics, rendering) and pinocchio (IK), so the
two kinematic models cannot drift apart. The Panda comes as shipped; the UR10 gets the Panda
hand bolted on its ``tool0`` flange, which gives both robots the same physical two-finger
gripper and the same tool-centre-point convention (``panda_hand_tcp``: z out of the palm,
fingers closing along y).

Settings that make the Panda grasp physically in MuJoCo (probe: 20 of 20 lifts, see
DESIGN.md) live in :func:`scenes.workcell.add_robot`; this module only produces the URDF text,
the mesh assets and the per-robot constants.
"""

from __future__ import annotations

import functools
import pathlib
import re
import sysconfig
from dataclasses import dataclass

import numpy as np

__all__ = ["RobotConfig", "ROBOTS", "robot_config", "robot_urdf", "robot_assets", "erd_root", "home_q"]


@functools.cache
def erd_root() -> pathlib.Path:
    """Folder of ``example-robot-data``'s robots (the wheel has no Python module to ask)."""
    candidates = [
        pathlib.Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix/share/example-robot-data/robots",
        pathlib.Path(sysconfig.get_paths()["platlib"]) / "cmeel.prefix/share/example-robot-data/robots",
    ]
    for path in candidates:
        if path.is_dir():
            return path
    raise FileNotFoundError(
        "example-robot-data is not installed (looked in "
        + ", ".join(str(c) for c in candidates)
        + "); run `pip install example-robot-data`"
    )


@dataclass(frozen=True)
class RobotConfig:
    """Constants of one robot arm with the Panda hand.

    Attributes:
        name: registry key, ``"panda"`` or ``"ur10"``.
        arm_joints: names of the actuated arm joints, base to flange.
        home_q_rad: (n_arm,) joint positions of the ready pose, radians.
        kp: (n_arm,) position-actuator stiffness, N·m/rad (kv = kp/10).
        max_vel_rad_s: (n_arm,) joint velocity limits the trajectories must respect
            (MuJoCo does not enforce the URDF's).
        max_acc_rad_s2: (n_arm,) joint acceleration limits the trajectories must respect. The
            Panda's are Franka's datasheet values; Universal Robots publish none for the UR10,
            so its are our conservative choice (5 rad/s² for the base, shoulder and elbow, 10
            for the wrists).
        armature: reflected rotor inertia added to each arm joint, kg·m².
    """

    name: str
    arm_joints: tuple[str, ...]
    home_q_rad: tuple[float, ...]
    kp: tuple[float, ...]
    max_vel_rad_s: tuple[float, ...]
    max_acc_rad_s2: tuple[float, ...]
    armature: float = 0.1
    tcp_frame: str = "panda_hand_tcp"
    finger_joints: tuple[str, str] = ("panda_finger_joint1", "panda_finger_joint2")
    finger_open_m: float = 0.04
    """Per-finger opening of the open gripper, metres (0.08 m between the pads)."""

    @property
    def n_arm(self) -> int:
        return len(self.arm_joints)


ROBOTS: dict[str, RobotConfig] = {
    "panda": RobotConfig(
        name="panda",
        arm_joints=tuple(f"panda_joint{i}" for i in range(1, 8)),
        home_q_rad=(0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785),
        kp=(4500, 4500, 3500, 3500, 2000, 2000, 2000),
        max_vel_rad_s=(2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61),
        max_acc_rad_s2=(15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0),
    ),
    "ur10": RobotConfig(
        name="ur10",
        arm_joints=(
            "shoulder_pan_joint",
            "shoulder_lift_joint",
            "elbow_joint",
            "wrist_1_joint",
            "wrist_2_joint",
            "wrist_3_joint",
        ),
        home_q_rad=(0.0, -1.9, 2.0, -1.67, -1.5708, 0.0),
        kp=(12000, 12000, 8000, 3000, 3000, 3000),
        max_vel_rad_s=(2.16, 2.16, 3.15, 3.2, 3.2, 3.2),
        max_acc_rad_s2=(5.0, 5.0, 5.0, 10.0, 10.0, 10.0),
        armature=0.2,
    ),
}


def robot_config(name: str) -> RobotConfig:
    try:
        return ROBOTS[name]
    except KeyError:
        raise ValueError(f"unknown robot {name!r}; known robots: {sorted(ROBOTS)}") from None


_PACKAGE_RE = re.compile(r'filename="package://example-robot-data/robots/([^"]+)"')


def _flatten_mesh_paths(urdf: str) -> str:
    """``package://example-robot-data/robots/x/meshes/collision/link1.stl`` → ``link1.stl``."""
    return _PACKAGE_RE.sub(lambda m: f'filename="{pathlib.PurePosixPath(m.group(1)).name}"', urdf)


def _panda_hand_block(panda_urdf: str) -> str:
    """The hand, fingers and TCP of the Panda URDF: everything from ``panda_hand_joint`` on."""
    start = panda_urdf.index('<joint name="panda_hand_joint"')
    end = panda_urdf.rindex("</robot>")
    block = panda_urdf[start:end]
    return block.replace('<parent link="panda_link8"/>', '<parent link="tool0"/>')


@functools.cache
def robot_urdf(name: str) -> str:
    """URDF text of robot ``name`` with flat mesh file names (see :func:`robot_assets`).

    The ``<mujoco>`` block keeps static bodies unfused so that the TCP body exists in MuJoCo
    under the same name as pinocchio's frame.
    """
    robot_config(name)
    root = erd_root()
    panda = (root / "panda_description/urdf/panda.urdf").read_text()
    if name == "panda":
        urdf = panda
    else:
        ur = (root / "ur_description/urdf/ur10_robot.urdf").read_text()
        # The flange joint of example-robot-data's UR10 points tool0's z out of the flange;
        # the hand mounts on it directly, rotated like on the Panda's flange.
        ur = ur.replace('<link name="world"/>', "")
        ur = re.sub(r'<joint name="world_joint".*?</joint>', "", ur, flags=re.S)
        ur = re.sub(r"<transmission.*?</transmission>", "", ur, flags=re.S)
        ur = re.sub(r"<gazebo.*?</gazebo>", "", ur, flags=re.S)
        end = ur.rindex("</robot>")
        urdf = ur[:end] + _panda_hand_block(panda) + "</robot>\n"
    urdf = _flatten_mesh_paths(urdf)
    mujoco_block = '<mujoco><compiler fusestatic="false"/></mujoco>'
    head_end = urdf.index(">", urdf.index("<robot")) + 1
    return urdf[:head_end] + mujoco_block + urdf[head_end:]


@functools.cache
def robot_assets(name: str) -> dict[str, bytes]:
    """Collision meshes the URDF names, by flat file name (MuJoCo's ``assets=`` dict)."""
    root = erd_root()
    urdf = robot_urdf(name)
    wanted = set(re.findall(r'filename="([^"]+\.stl)"', urdf, flags=re.I))
    found: dict[str, bytes] = {}
    for sub in ("panda_description/meshes/collision", "ur_description/meshes/ur10/collision"):
        for path in (root / sub).glob("*.stl"):
            if path.name in wanted:
                found[path.name] = path.read_bytes()
    missing = wanted - set(found)
    if missing:
        raise FileNotFoundError(f"collision meshes missing from example-robot-data: {sorted(missing)}")
    return found


def home_q(name: str) -> np.ndarray:
    """(n_arm,) float64 ready pose of robot ``name``, radians."""
    return np.asarray(robot_config(name).home_q_rad, dtype=np.float64)
