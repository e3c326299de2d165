"""One demonstration: an oracle episode cut to T frames, with the target object's flow.

:func:`record_demo` runs the scripted oracle of a fresh episode, renders the first frame
(RGB, depth, segmentation), samples grid keypoints on the target object, and tracks them
with the simulator's ground truth through T frames spread uniformly over the episode
(visibility from each frame's rendered depth). The result is a plain :class:`Demo`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import mujoco
import numpy as np

from sadiff_core.perception.boxes import Box, box_from_mask, boxes_from_segmentation
from sadiff_core.perception.keypoints import KeypointConfig, KeypointError, grid_keypoints
from sadiff_core.perception.tracking import GTTrackConfig, track_ground_truth
from scenes.registry import make_episode
from scenes.render import CameraRenderer, RenderConfig
from scenes.task import Episode, quat_to_mat

__all__ = [
    "DemoConfig",
    "Demo",
    "DemoError",
    "OracleFailure",
    "DemoRecorder",
    "record_demo",
    "frame_ticks",
    "target_keypoints",
]


class DemoError(RuntimeError):
    """A seed that gives no usable demonstration."""


class OracleFailure(DemoError):
    """The oracle did not solve the episode."""


@dataclass(frozen=True)
class DemoConfig:
    """Attributes:
    width_px, height_px: image size of every rendered frame (model default 128 × 128).
    n_frames: T, frames the episode is downsampled to (uniform in time, first and last tick
        included).
    keypoints: grid and N of the target's keypoints.
    gt: ground-truth tracker settings (visibility tolerance).
    """

    width_px: int = 128
    height_px: int = 128
    n_frames: int = 32
    keypoints: KeypointConfig = field(default_factory=KeypointConfig)
    gt: GTTrackConfig = field(default_factory=GTTrackConfig)

    def __post_init__(self) -> None:
        RenderConfig(self.width_px, self.height_px)  # validates the size
        if self.n_frames < 2:
            raise ValueError(f"n_frames must be ≥ 2, got {self.n_frames}")

    @property
    def render(self) -> RenderConfig:
        return RenderConfig(width_px=self.width_px, height_px=self.height_px)


@dataclass
class Demo:
    """A demonstration, T frames, N keypoints on the target object.

    Attributes:
        task, skill, seed, variant, robot, instruction: what was run.
        target: name of the object the flow describes; target_body: its moving MuJoCo body
            (the part for articulated objects).
        ticks: (T,) int control ticks (10 ms) of the episode the frames come from.
        t_s: (T,) float64 their times, seconds.
        n_ticks: length of the whole episode, control ticks.
        keypoints_px: (N, 2) float32 first-frame keypoints (pixels, centres at +0.5).
        flow_px: (T, N, 2) float32 ground-truth tracks; flow_px[0] == keypoints_px.
        visible: (T, N) bool visibility (in the image and passing the depth test).
        rgb0: (H, W, 3) uint8 first frame; depth0_m: (H, W) float32 metres along the optical axis.
        seg0: (H, W) int16 index into ``object_names`` per pixel, −1 for none.
        object_names, object_roles: every object of the scene, task objects first, distractors last.
        K: (3, 3) float64 intrinsics; T_base_cam: (4, 4) float64 camera (OpenCV) → base.
        boxes: visible task objects' boxes (non-distractors) in the first frame, by name.
        distractor_boxes: visible distractors' boxes, by name.
        target_box_xyxy_px: box of the target's moving part, from which the keypoints come.
        T_base_obj: (T, 4, 4) float64 pose of the target body in the base frame.
        T_base_tcp: (T, 4, 4) float64 measured TCP pose.
        q_rad: (T, n_arm) float64 measured arm joints; gripper_m: (T,) float64 finger opening.
        gen_time_s: wall time spent making it, seconds.
        success: the oracle's verdict (always True unless recorded with ``require_success=False``).
    """

    task: str
    skill: str
    seed: int
    variant: str
    robot: str
    instruction: str
    target: str
    target_body: str
    ticks: np.ndarray
    t_s: np.ndarray
    n_ticks: int
    keypoints_px: np.ndarray
    flow_px: np.ndarray
    visible: np.ndarray
    rgb0: np.ndarray
    depth0_m: np.ndarray
    seg0: np.ndarray
    object_names: list[str]
    object_roles: list[str]
    K: np.ndarray
    T_base_cam: np.ndarray
    boxes: dict[str, Box]
    distractor_boxes: dict[str, Box]
    target_box_xyxy_px: tuple[float, float, float, float]
    T_base_obj: np.ndarray
    T_base_tcp: np.ndarray
    q_rad: np.ndarray
    gripper_m: np.ndarray
    gen_time_s: float = 0.0
    success: bool = True

    @property
    def n_frames(self) -> int:
        return int(self.flow_px.shape[0])

    @property
    def n_points(self) -> int:
        return int(self.flow_px.shape[1])


def frame_ticks(n_ticks: int, n_frames: int) -> np.ndarray:
    """(n_frames,) int64 ticks spread uniformly over an episode of ``n_ticks`` (first and last kept)."""
    if n_ticks < 1:
        raise DemoError("the episode recorded no ticks")
    return np.round(np.linspace(0, n_ticks - 1, n_frames)).astype(np.int64)


def target_keypoints(mask: np.ndarray, cfg: KeypointConfig, what: str) -> tuple[tuple, np.ndarray]:
    """(box, (N, 2) keypoints) of the target's first-frame ``mask`` (H, W) bool.

    Raises:
        DemoError: the mask is empty, or too small for the keypoint grid (``what`` names the
            episode and its target in the message).
    """
    box = box_from_mask(mask)
    if box is None:
        raise DemoError(f"{what}: the target is not visible in the first frame")
    try:
        return box, grid_keypoints(mask, box, cfg)
    except KeypointError as e:
        raise DemoError(f"{what}: {e}") from None


def _subtree_geom_map(model: mujoco.MjModel, body: str) -> np.ndarray:
    """(ngeom,) int16: 0 for geoms on ``body`` or its descendants, −1 otherwise."""
    root = model.body(body).id
    in_tree = np.zeros(model.nbody, dtype=bool)
    for b in range(model.nbody):
        c = b
        while c != 0 and c != root:
            c = model.body_parentid[c]
        in_tree[b] = c == root
    return np.where(in_tree[model.geom_bodyid], 0, -1).astype(np.int16)


class DemoRecorder:
    """Builds one episode and turns its oracle run into a :class:`Demo`.

    Use as a context manager (it holds two offscreen renderers: the camera, and one that
    segments the target's moving part). After :meth:`record`,
    :meth:`render_rgb` re-renders any recorded tick (for videos, e.g. the LK evaluation).
    """

    def __init__(self, task: str, seed: int, variant: str = "train", cfg: DemoConfig | None = None) -> None:
        self.cfg = cfg or DemoConfig()
        self.t_start = time.perf_counter()
        self.ep: Episode = make_episode(task, seed, variant)
        self.renderer: CameraRenderer = self.ep.renderer(self.cfg.render)
        # Segments the target's moving part only: for an articulated target whose object also
        # covers a carcass, only the part follows the recorded pose.
        part = self.ep.objects[self.ep.layout.target].part
        K, T_base_cam = self.ep.camera(self.cfg.width_px, self.cfg.height_px)
        self.part_renderer = CameraRenderer(
            self.ep.model, K, T_base_cam, _subtree_geom_map(self.ep.model, part), [part], self.cfg.render
        )
        self._recorded = False

    def close(self) -> None:
        self.renderer.close()
        self.part_renderer.close()

    def __enter__(self) -> "DemoRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _set_tick(self, tick: int) -> None:
        ep = self.ep
        ep.data.qpos[:] = ep.recording.qpos[tick]
        mujoco.mj_forward(ep.model, ep.data)

    def render_rgb(self, ticks: np.ndarray) -> np.ndarray:
        """(F, H, W, 3) uint8 frames of recorded ticks."""
        out = []
        for k in np.asarray(ticks, dtype=np.int64):
            self._set_tick(int(k))
            out.append(self.renderer.rgb(self.ep.data))
        return np.stack(out)

    def render_depth(self, ticks: np.ndarray) -> np.ndarray:
        """(F, H, W) float32 depth of recorded ticks, metres."""
        out = []
        for k in np.asarray(ticks, dtype=np.int64):
            self._set_tick(int(k))
            out.append(self.renderer.depth(self.ep.data))
        return np.stack(out)

    def target_masks(self, ticks: np.ndarray | None = None) -> np.ndarray:
        """(F, H, W) bool pixels of the target's moving part at recorded ticks (None: the current state, F = 1)."""
        if ticks is None:
            return (self.part_renderer.segmentation(self.ep.data) == 0)[None]
        out = []
        for k in np.asarray(ticks, dtype=np.int64):
            self._set_tick(int(k))
            out.append(self.part_renderer.segmentation(self.ep.data) == 0)
        return np.stack(out)

    def record(self, require_success: bool = True) -> Demo:
        """Run the oracle and build the demo.

        Args:
            require_success: raise when the oracle fails (datasets); False keeps the episode
                anyway (tracker evaluations, where only the motion matters).
        Raises:
            OracleFailure: the oracle did not succeed (and ``require_success``).
            DemoError: the target is not visible in the first frame.
        """
        if self._recorded:
            raise DemoError("record() runs the oracle once per episode; make a new DemoRecorder")
        self._recorded = True
        ep, cfg = self.ep, self.cfg
        target = ep.layout.target
        tobj = ep.objects[target]
        # The first frame is rendered before the oracle runs: the reset state is tick 0.
        obs0 = self.renderer.observe(ep.data)
        mask = self.target_masks(None)[0]
        box, keypoints = target_keypoints(mask, cfg.keypoints, f"{ep.task.name} seed {ep.seed} (target {target!r})")
        boxes = boxes_from_segmentation(obs0)
        roles = {o.name: o.role for o in ep.layout.objects}

        success = bool(ep.run_oracle())
        if require_success and not success:
            raise OracleFailure(f"{ep.task.name} seed {ep.seed} ({ep.variant}): the oracle did not succeed")
        rec = ep.recording.arrays()
        n_ticks = len(rec["t_s"])
        ticks = frame_ticks(n_ticks, cfg.n_frames)
        depths = self.render_depth(ticks)
        masks = self.target_masks(ticks)
        body = tobj.part
        pos = rec[f"pos/{body}"][ticks]
        quat = rec[f"quat/{body}"][ticks]
        T_base_obj = np.tile(np.eye(4), (len(ticks), 1, 1))
        for t in range(len(ticks)):
            T_base_obj[t, :3, :3] = quat_to_mat(quat[t])
            T_base_obj[t, :3, 3] = pos[t]
        gt = track_ground_truth(keypoints, obs0.depth_m, obs0.K, obs0.T_base_cam, T_base_obj, depths, masks, cfg.gt)
        return Demo(
            task=ep.task.name,
            skill=ep.task.skill,
            seed=ep.seed,
            variant=ep.variant,
            robot=ep.robot.name,
            instruction=ep.instruction,
            target=target,
            target_body=body,
            ticks=ticks,
            t_s=rec["t_s"][ticks].astype(np.float64),
            n_ticks=n_ticks,
            keypoints_px=keypoints,
            flow_px=gt.flow_px,
            visible=gt.visible,
            rgb0=obs0.rgb,
            depth0_m=obs0.depth_m,
            seg0=obs0.seg,
            object_names=list(obs0.object_names),
            object_roles=[roles[n] for n in obs0.object_names],
            K=obs0.K,
            T_base_cam=obs0.T_base_cam,
            boxes={n: b for n, b in boxes.items() if roles[n] != "distractor"},
            distractor_boxes={n: b for n, b in boxes.items() if roles[n] == "distractor"},
            target_box_xyxy_px=box,
            T_base_obj=T_base_obj,
            T_base_tcp=rec["T_base_tcp"][ticks].astype(np.float64),
            q_rad=rec["q_rad"][ticks].astype(np.float64),
            gripper_m=rec["gripper_m"][ticks].astype(np.float64),
            gen_time_s=time.perf_counter() - self.t_start,
            success=success,
        )


def record_demo(task_name: str, seed: int, variant: str = "train", cfg: DemoConfig | None = None) -> Demo:
    """Run the oracle of ``make_episode(task_name, seed, variant)`` and return its demo.

    Raises:
        OracleFailure: the oracle did not succeed on this seed.
        DemoError: the seed gives no usable demo (target not visible).
    """
    with DemoRecorder(task_name, seed, variant, cfg) as rec:
        return rec.record()
