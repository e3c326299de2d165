"""Task base class and the episode it runs in.

A :class:`Task` knows how to populate a workcell with its objects for a seed and variant,
how to phrase the instruction, what physical state counts as success, and how a scripted
oracle solves it. An :class:`Episode` is one seeded instance: the compiled MuJoCo model,
the objects and their descriptors, the robot with its IK, and a recorder of every control
tick (joint positions, TCP pose, object poses) from which demonstrations are cut.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from robot.commander import CONTROL_DT_S, ArmCommander
from robot.ik import arm_ik
from robot.names import VARIANTS
from robot.robots import RobotConfig, home_q, robot_config
from scenes.objects import SceneObject
from scenes.workcell import WorkcellConfig, build_workcell

if TYPE_CHECKING:
    from scenes.render import CameraRenderer, RenderConfig

__all__ = ["Task", "Layout", "Episode", "Placer", "Recording", "TaskError", "quat_to_mat"]


class TaskError(ValueError):
    """A task, seed or variant that cannot be built."""


class Placer:
    """Rejection sampler of non-overlapping table positions (discs in the xy plane)."""

    def __init__(self, rng: np.random.Generator, x_range=(0.33, 0.72), y_range=(-0.32, 0.32)) -> None:
        self.rng = rng
        self.x_range = x_range
        self.y_range = y_range
        self.discs: list[tuple[float, float, float]] = []

    def occupy(self, xy, radius_m: float) -> None:
        self.discs.append((float(xy[0]), float(xy[1]), float(radius_m)))

    def free(self, xy, radius_m: float) -> bool:
        return all(np.hypot(xy[0] - x, xy[1] - y) >= radius_m + r for x, y, r in self.discs)

    def sample(self, radius_m: float, x_range=None, y_range=None, tries: int = 200) -> np.ndarray | None:
        """A free (2,) position for a disc of ``radius_m`` inside the ranges, or None."""
        xr = x_range or self.x_range
        yr = y_range or self.y_range
        for _ in range(tries):
            xy = np.array([self.rng.uniform(*xr), self.rng.uniform(*yr)])
            if self.free(xy, radius_m):
                self.occupy(xy, radius_m)
                return xy
        return None


@dataclass
class Layout:
    """What a task put in the scene for one seed.

    Attributes:
        objects: every named object, task objects first, distractors last.
        target: name of the object whose motion the flow describes (the one the skill moves).
        params: task-specific numbers the success check and oracle use (goal position, …).
    """

    objects: list[SceneObject]
    target: str
    params: dict = field(default_factory=dict)


@dataclass
class Recording:
    """Every control tick of an episode (K ticks of CONTROL_DT_S).

    Attributes:
        t_s: (K,) time, seconds.
        q_rad: (K, n_arm) measured arm joint positions.
        gripper_m: (K,) measured finger opening (one finger), metres.
        T_base_tcp: (K, 4, 4) measured TCP pose.
        body_pos_m: dict body → (K, 3) world position.
        body_quat: dict body → (K, 4) (w, x, y, z) orientation.
    """

    t_s: list = field(default_factory=list)
    q_rad: list = field(default_factory=list)
    gripper_m: list = field(default_factory=list)
    T_base_tcp: list = field(default_factory=list)
    body_pos_m: dict = field(default_factory=dict)
    body_quat: dict = field(default_factory=dict)
    qpos: list = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        out = {
            "t_s": np.asarray(self.t_s),
            "q_rad": np.asarray(self.q_rad),
            "gripper_m": np.asarray(self.gripper_m),
            "T_base_tcp": np.asarray(self.T_base_tcp),
            "qpos": np.asarray(self.qpos),
        }
        for k, v in self.body_pos_m.items():
            out[f"pos/{k}"] = np.asarray(v)
            out[f"quat/{k}"] = np.asarray(self.body_quat[k])
        return out

    def __len__(self) -> int:
        return len(self.t_s)


class Task(abc.ABC):
    """One task of the skill suite.

    Subclasses set ``name`` and ``skill`` and implement :meth:`populate`, :meth:`instruction`,
    :meth:`success` and :meth:`oracle`; :meth:`on_tick` may track state over time (lifting,
    area wiped).
    """

    name: str = ""
    skill: str = ""
    horizon_s: float = 20.0
    """Hard cap on an oracle episode's length."""

    @abc.abstractmethod
    def populate(self, spec: mujoco.MjSpec, rng: np.random.Generator, variant: str, placer: Placer) -> Layout:
        """Add this task's objects to ``spec`` (positions drawn from ``rng``)."""

    @abc.abstractmethod
    def instruction(self, layout: Layout, rng: np.random.Generator) -> str:
        """The instruction for this layout (template drawn from ``rng``)."""

    @property
    def templates(self) -> tuple[str, ...]:
        """The instruction templates :meth:`instruction` draws from, with object phrases as
        ``{name}`` placeholders (``{obj}``, ``{dest}``, ``{fixture}``…) and ``{prep}`` for a
        preposition, ``{pos}`` for a drawer's position word."""
        return ()

    def placeholders(self, layout: Layout) -> dict[str, str]:
        """Placeholder → the object it names, for instruction templates of this task
        (``{obj}`` → ``"obj"``…): by default every task object under its own name."""
        return {o.name: o.name for o in layout.objects if o.role != "distractor"}

    @abc.abstractmethod
    def success(self, ep: "Episode") -> bool:
        """Whether the physical state of ``ep`` satisfies the task."""

    @abc.abstractmethod
    def oracle(self, ep: "Episode") -> None:
        """Solve the task in ``ep`` by scripted motions (may read simulator state)."""

    def on_reset(self, ep: "Episode") -> None:
        """Initialise per-episode trackers (called after the model is compiled)."""

    def on_tick(self, ep: "Episode") -> None:
        """Update trackers once per control tick."""

    def progress(self, ep: "Episode") -> dict:
        """Numbers behind the success verdict (for tables and debugging)."""
        return {}


def quat_to_mat(q_wxyz: np.ndarray) -> np.ndarray:
    m = np.empty(9)
    mujoco.mju_quat2Mat(m, np.asarray(q_wxyz, float))
    return m.reshape(3, 3)


class Episode(ArmCommander):
    """One seeded instance of a task in MuJoCo, with the robot under position control.

    Args:
        task: the task.
        seed: episode seed; everything random is drawn from it.
        variant: one of :data:`VARIANTS`; ``embodiment`` swaps the Panda for the UR10.
        workcell: base workcell settings (the variant may alter table and light).
    """

    def __init__(self, task: Task, seed: int, variant: str = "train", workcell: WorkcellConfig | None = None) -> None:
        from scenes.randomize import add_distractors, randomize_workcell

        if variant not in VARIANTS:
            raise TaskError(f"unknown variant {variant!r}; accepted: {', '.join(VARIANTS)}")
        if not isinstance(seed, (int, np.integer)) or seed < 0:
            raise TaskError(f"seed must be a non-negative integer, got {seed!r}")
        self.task = task
        self.seed = int(seed)
        self.variant = variant
        self.rng = np.random.default_rng([self.seed, _stable_hash(task.name)])
        base = workcell or WorkcellConfig(robot="ur10" if variant == "embodiment" else "panda")
        self.workcell = randomize_workcell(base, self.rng, variant)
        spec = build_workcell(self.workcell)
        placer = Placer(self.rng)
        self.layout = task.populate(spec, self.rng, variant, placer)
        self.layout.objects += add_distractors(spec, self.rng, placer, self.layout.objects, variant)
        self.spec = spec
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.objects: dict[str, SceneObject] = {o.name: o for o in self.layout.objects}
        self.instruction = task.instruction(self.layout, self.rng)
        self.robot: RobotConfig = robot_config(self.workcell.robot)
        self.ik = arm_ik(self.robot.name)
        self._arm_qadr = np.array([self.model.joint(n).qposadr[0] for n in self.robot.arm_joints])
        self._arm_dadr = np.array([self.model.joint(n).dofadr[0] for n in self.robot.arm_joints])
        self._arm_act = np.array([self.model.actuator(f"act_{n}").id for n in self.robot.arm_joints])
        self._grip_act = self.model.actuator("act_gripper").id
        self._finger_qadr = self.model.joint(self.robot.finger_joints[0]).qposadr[0]
        self._tcp_body = self.model.body(self.robot.tcp_frame).id
        self._tracked = [o.part for o in self.layout.objects] + list(self.layout.params.get("tracked_bodies", []))
        self._tracked = list(dict.fromkeys(self._tracked))
        self._substeps = int(round(CONTROL_DT_S / self.model.opt.timestep))
        self.recording = Recording()
        self.q_cmd = home_q(self.robot.name)
        self.grip_cmd = self.robot.finger_open_m
        self._reset_state()
        task.on_reset(self)

    # ------------------------------------------------------------------ state
    def _reset_state(self) -> None:
        d, m = self.data, self.model
        mujoco.mj_resetData(m, d)
        d.qpos[self._arm_qadr] = self.q_cmd
        d.qpos[self._finger_qadr] = self.grip_cmd
        d.qpos[self.model.joint(self.robot.finger_joints[1]).qposadr[0]] = self.grip_cmd
        d.ctrl[self._arm_act] = self.q_cmd
        d.ctrl[self._grip_act] = self.grip_cmd
        mujoco.mj_forward(m, d)
        # Let the objects settle under gravity before anything is observed.
        for _ in range(150):
            mujoco.mj_step(m, d)
        self.data.time = 0.0
        self._record()

    @property
    def time_s(self) -> float:
        return float(self.data.time)

    def q_arm(self) -> np.ndarray:
        """(n_arm,) measured arm joint positions, radians."""
        return self.data.qpos[self._arm_qadr].copy()

    def gripper_opening_m(self) -> float:
        return float(self.data.qpos[self._finger_qadr])

    def tcp_pose(self) -> np.ndarray:
        """T_base_tcp (4, 4) as simulated."""
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[self._tcp_body].reshape(3, 3)
        T[:3, 3] = self.data.xpos[self._tcp_body]
        return T

    def joint_kinds(self) -> dict[str, str]:
        """Object name → "slide" / "hinge" of every moving part of the episode."""
        hinge = mujoco.mjtJoint.mjJNT_HINGE
        return {
            o.name: "hinge" if self.model.joint(o.joint).type == hinge else "slide"
            for o in self.layout.objects
            if o.joint
        }

    def body_pose(self, body: str) -> np.ndarray:
        """T_base_body (4, 4) of MuJoCo body ``body`` (base = world)."""
        b = self.model.body(body).id
        T = np.eye(4)
        T[:3, :3] = self.data.xmat[b].reshape(3, 3)
        T[:3, 3] = self.data.xpos[b]
        return T

    def joint_pos(self, joint: str) -> float:
        return float(self.data.qpos[self.model.joint(joint).qposadr[0]])

    def joint_range(self, joint: str) -> tuple[float, float]:
        lo, hi = self.model.joint(joint).range
        return float(lo), float(hi)

    def geom_object_map(self) -> np.ndarray:
        """(ngeom,) int index into ``layout.objects`` of each geom's object, −1 for none.

        A geom belongs to the nearest object root on its body's parent chain, so the drawer
        of a cabinet (its own object, rooted at the drawer body) is told apart from the carcass.
        """
        root_obj = {self.model.body(o.body).id: i for i, o in enumerate(self.layout.objects)}
        body_obj = -np.ones(self.model.nbody, dtype=np.int32)
        for b in range(self.model.nbody):
            c = b
            while c != 0 and c not in root_obj:
                c = self.model.body_parentid[c]
            body_obj[b] = root_obj.get(c, -1)
        return body_obj[self.model.geom_bodyid]

    # ---------------------------------------------------------------- control
    def _record(self) -> None:
        r, d = self.recording, self.data
        r.t_s.append(float(d.time))
        r.q_rad.append(self.q_arm())
        r.gripper_m.append(self.gripper_opening_m())
        r.T_base_tcp.append(self.tcp_pose())
        r.qpos.append(d.qpos.copy())
        for body in self._tracked:
            b = self.model.body(body).id
            r.body_pos_m.setdefault(body, []).append(d.xpos[b].copy())
            r.body_quat.setdefault(body, []).append(d.xquat[b].copy())

    def tick(self) -> None:
        """Apply the commands for one control period and record the result."""
        d = self.data
        d.ctrl[self._arm_act] = self.q_cmd
        d.ctrl[self._grip_act] = self.grip_cmd
        for _ in range(self._substeps):
            mujoco.mj_step(self.model, d)
        self.task.on_tick(self)
        self._record()

    # ---------------------------------------------------------------- verdict
    def success(self) -> bool:
        return bool(self.task.success(self))

    def run_oracle(self) -> bool:
        """Run the task's oracle from the reset state; returns the success verdict."""
        self.task.oracle(self)
        return self.success()

    def object_by_role(self, role: str) -> SceneObject:
        for o in self.layout.objects:
            if o.role == role:
                return o
        raise KeyError(f"task {self.task.name} has no object with role {role!r}")

    def camera(self, width_px: int = 128, height_px: int = 128) -> tuple[np.ndarray, np.ndarray]:
        """(K (3, 3), T_base_cam (4, 4)) of the fixed camera at the given image size."""
        from scenes.workcell import camera_intrinsics, camera_pose

        cam = self.workcell.camera
        return camera_intrinsics(cam, width_px, height_px), camera_pose(cam)

    def renderer(self, cfg: "RenderConfig | None" = None) -> "CameraRenderer":
        """A renderer of this episode's camera (close it, or use it as a context manager)."""
        from scenes.render import CameraRenderer, RenderConfig

        cfg = cfg or RenderConfig()
        K, T_base_cam = self.camera(cfg.width_px, cfg.height_px)
        names = [o.name for o in self.layout.objects]
        return CameraRenderer(self.model, K, T_base_cam, self.geom_object_map(), names, cfg)

    def describe(self) -> dict:
        return {
            "task": self.task.name,
            "skill": self.task.skill,
            "seed": self.seed,
            "variant": self.variant,
            "robot": self.robot.name,
            "instruction": self.instruction,
            "target": self.layout.target,
            "objects": [o.to_dict() for o in self.layout.objects],
        }


def _stable_hash(text: str) -> int:
    """A hash of ``text`` that does not change between Python processes (unlike ``hash``)."""
    h = 2166136261
    for ch in text.encode():
        h = ((h ^ ch) * 16777619) & 0xFFFFFFFF
    return h
