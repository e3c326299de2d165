"""The Meta-World folder of a tab: open an episode of AVDC's protocol, see its boxes, skill and
flow, its lifted path in the 3D view, and play back the Sawyer executing it.

The folder calls its :class:`~app.metaworld_session.MetaWorldSession` and draws what it holds,
as :mod:`app.panels` does for the suite. It shares the tab's 3D view: opening a Meta-World
episode replaces the suite's scene there with the camera's point cloud (``on_open`` tells the
tab), and opening a suite episode again replaces it back. The camera images live in the
folder: the boxes, the flow's frames and the run's frames, each sent once and shown by
visibility (:class:`~app.image_pool.ImagePool`).
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np
import viser

from app.config import StudioConfig
from app.error_display import ErrorDisplay
from app.image_pool import ImagePool
from app.image_view import draw_boxes, draw_track_frames
from app.markdown import md_escape
from app.metaworld_session import MAX_REPLANS, MetaWorldSession
from app.plan_panels import skill_markdown
from app.plan_view import PATH_COLOURS, LiftGlyphs, PlanView
from app.player import Player
from app.scene_view import SceneView
from sadiff_core.eval.metaworld_rollout import MW_PERCEPTIONS
from sadiff_core.planner import PlanningError
from scenes.metaworld.client import MetaWorldError
from scenes.metaworld.protocol import CAMERAS, MAX_STEPS, TASKS

__all__ = ["MetaWorldPanel"]

PERCEPTION_LABELS = {
    "ground-truth": "segmentation masks (AVDC's)",
    "noisy": "noisy boxes + masks from depth",
}
"""What the perception picker shows for each of ``MW_PERCEPTIONS``."""


def _poses(points_m: np.ndarray) -> np.ndarray:
    """(K, 3) positions → (K, 4, 4) poses without rotation (what the path glyph draws)."""
    T = np.tile(np.eye(4), (len(points_m), 1, 1))
    T[:, :3, 3] = points_m
    return T


class MetaWorldPanel:
    """The Meta-World folder on a tab's GUI.

    Args:
        gui: the tab's GUI. view, plan_view: the tab's 3D view and plan glyphs (shared with the suite).
        session: the tab's Meta-World session. config: studio settings.
        errors: the tab's error display. lock: the tab's lock (one callback's call and redraw at a time).
        on_open: called after an episode opened (the tab clears its suite plan).
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        view: SceneView,
        plan_view: PlanView,
        session: MetaWorldSession,
        config: StudioConfig,
        errors: ErrorDisplay,
        lock: threading.RLock,
        on_open: Callable[[], None] | None = None,
    ) -> None:
        self.gui, self.view, self.plan_view, self.session = gui, view, plan_view, session
        self.config, self.errors, self._lock, self.on_open = config, errors, lock, on_open
        with gui.add_folder("Meta-World (AVDC's protocol)", expand_by_default=False) as self.folder:
            gui.add_markdown(
                "An episode of the Meta-World benchmark as `sadiff-metaworld eval` runs it: the first "
                "frame, the named objects' masks, the Meta-World model's skill and flow, the hand's "
                "subgoals and the Sawyer executing them, replanning from the new frame."
            )
            self.task = gui.add_dropdown("MW task", TASKS, initial_value=TASKS[0])
            self.camera = gui.add_dropdown("MW camera", CAMERAS, initial_value=CAMERAS[0])
            self.seed = gui.add_number("MW seed", 0, min=0, max=config.max_seed, step=1, hint="0–24: the evaluation's")
            self.perception = gui.add_dropdown(
                "MW perception",
                [PERCEPTION_LABELS[p] for p in MW_PERCEPTIONS],
                initial_value=PERCEPTION_LABELS[MW_PERCEPTIONS[0]],
            )
            self.open_button = gui.add_button("Open Meta-World episode", icon=viser.Icon.FOLDER_OPEN)
            self.episode_md = gui.add_markdown("")
            self.plan_button = gui.add_button("Plan Meta-World episode", icon=viser.Icon.ROUTE, disabled=True)
            self.skill_md = gui.add_markdown("")
            self.replans = gui.add_slider(
                "Replans", min=0, max=MAX_REPLANS, step=1, initial_value=5, hint="AVDC's protocol: 0 or 5"
            )
            self.run_button = gui.add_button("Run Meta-World episode", icon=viser.Icon.PLAYER_PLAY, disabled=True)
            self.verdict_md = gui.add_markdown("")
            self.error_md = gui.add_markdown("", visible=False)
            blank = np.full((config.display_px, config.display_px, 3), 235, dtype=np.uint8)
            self.image = gui.add_image(blank, label="Meta-World camera · boxes", format="jpeg")
            self.frame_slider = gui.add_slider("MW frame", min=0, max=1, step=1, initial_value=0, disabled=True)
            self.play = gui.add_button("Play / pause", icon=viser.Icon.PLAYER_PLAY, disabled=True)
        self._flow_pool = ImagePool(gui, self.folder, self.image.order + 0.1)
        self._run_pool = ImagePool(gui, self.folder, self.image.order + 0.2)
        self._images: list[viser.GuiImageHandle] = []  # the animation's frames (the flow's or the run's)
        self._shown: viser.GuiImageHandle | None = None
        self._mode = ""  # "flow" or "run": what the slider and the player show
        self.showing = False
        """Whether the tab's 3D view shows this episode (the tab sets it False when it draws its own scene)."""
        self.player = Player(self._on_frame, fps=10.0, loop=False)

        self.open_button.on_click(lambda _: self.open())
        self.plan_button.on_click(lambda _: self.plan())
        self.run_button.on_click(lambda _: self.execute())
        self.play.on_click(lambda _: self.player.toggle())
        self.frame_slider.on_update(lambda _: self._from_slider())

    # ------------------------------------------------------------ actions
    def open(self) -> bool:
        """Open the picked episode and show its camera and point cloud. Returns success."""
        perception = next(p for p, label in PERCEPTION_LABELS.items() if label == self.perception.value)
        with self._lock:
            scene = self._attempt(
                self.episode_md,
                "Opening… (the first episode starts the Meta-World worker: seconds)",
                lambda: self.session.open(self.task.value, self.camera.value, self.seed.value, perception),
                "Could not open the Meta-World episode",
            )
            if scene is None:
                return False
            if self.on_open is not None:
                self.on_open()
            self.showing = True
            self._stop_animation()
            obs = scene.frame.observation
            xyz, valid = obs.pixel_points_base()
            self.view.show_observation(
                xyz[valid], obs.rgb.reshape(-1, 3)[valid], scene.display_K, obs.T_base_cam, scene.display_rgb
            )
            self.plan_view.clear()
            self.image.image = scene.display_rgb
            self.episode_md.content = (
                f"**{scene.task}** · seed {scene.seed} · camera `{scene.camera}` · "
                f"{PERCEPTION_LABELS[scene.perception]}  \nInstruction: *{md_escape(scene.instruction)}*"
            )
            self.skill_md.content = self.verdict_md.content = ""
            self.plan_button.disabled = False
            self.run_button.disabled = False
            return True

    def plan(self) -> bool:
        """Plan the first frame and show the boxes, skill, flow and lifted path. Returns success."""
        with self._lock:
            plan = self._attempt(
                self.skill_md, "Planning…", self.session.plan_first_frame, "Could not plan the Meta-World episode"
            )
            if plan is None:
                return False
            scene, prop, lifted = self.session.scene, plan.proposal, plan.lifted
            px = self.session.rollout.size_px
            labels = [f"{b.role}: {b.phrase}" for b in plan.boxes]
            boxed = draw_boxes(scene.display_rgb, plan.boxes, labels, px)
            self.image.image = boxed
            b = lifted.best
            frames = draw_track_frames(boxed, prop.flows_px[b], px)
            self._animate("flow", self._flow_pool.fill(frames, (f"flow · frame {t}" for t in range(len(frames)))))
            self.plan_view.show_lifting(
                LiftGlyphs.from_lifting(
                    lifted.points_base_m, lifted.T_base_rel[b], lifted.centroid_base_m[b], lifted.prior_base_m[b]
                )
            )
            self.plan_view.show_tcp_path(_poses(np.array([g.position_m for g in plan.subgoals])), every=1)
            grips = sum(1 for g, h in zip(plan.subgoals, plan.subgoals[1:]) if g.grip != h.grip)
            self.skill_md.content = (
                skill_markdown(prop.skill_probs, prop.skill, 0.0)
                + f"\n\n{len(prop.flows_px)} flow samples, #{b} lifted best · {len(plan.subgoals)} hand subgoals"
                f" ({grips} grip change{'s' * (grips != 1)}) · planned in {plan.plan_s:.2f} s  \n"
                f"<span style='color:rgb{PATH_COLOURS['lifted']}'>━ lifted path</span> · "
                f"<span style='color:rgb{PATH_COLOURS['prior']}'>━ prior φ</span> · "
                f"<span style='color:rgb{PATH_COLOURS['tcp']}'>━ hand</span>"
            )
            self.player.play()
            return True

    def execute(self) -> bool:
        """Run the episode from its seed with the chosen replans and play it back. Returns success."""
        with self._lock:
            run = self._attempt(
                self.verdict_md,
                "Running… (the camera is rendered every few steps)",
                lambda: self.session.execute(int(self.replans.value)),
                "Could not run the Meta-World episode",
            )
            if run is None:
                return False
            labels = [f"step {k}" + (" · plan" if k in run.plan_steps else "") for k in run.frame_steps]
            self._animate("run", self._run_pool.fill(run.frames_rgb, labels))
            self.plan_view.show_tcp_path(_poses(run.hand_world_m))
            verdict = "**Success**" if run.success else "**Failed**"
            why = f" — {md_escape(run.error)}" if run.error else ""
            replans = len(run.plans) - 1
            self.verdict_md.content = (
                f"{verdict} at step {run.steps} of {MAX_STEPS}{why}  \n"
                f"{len(run.plans)} plan{'s' * (len(run.plans) != 1)} ({replans} replan{'s' * (replans != 1)}, "
                f"at steps {', '.join(map(str, run.plan_steps))}) · ran in {run.wall_s:.1f} s"
            )
            self.player.play()
            return True

    # ------------------------------------------------------------ animation
    def _animate(self, mode: str, images: list[viser.GuiImageHandle]) -> None:
        """Play ``images`` (the flow's or the run's frames); the other animation's are hidden."""
        (self._run_pool if mode == "flow" else self._flow_pool).hide()
        self._mode, self._images, self._shown = mode, images, None
        self.image.visible = False
        self.frame_slider.max = max(1, len(images) - 1)
        self.frame_slider.value = 0
        self.frame_slider.disabled = self.play.disabled = len(images) < 2
        self.player.load(len(images))
        self._on_frame(0)

    def _stop_animation(self) -> None:
        self.player.load(0)
        self._flow_pool.hide()
        self._run_pool.hide()
        self._images, self._shown, self._mode = [], None, ""
        self.image.visible = True
        self.frame_slider.disabled = self.play.disabled = True

    def _on_frame(self, k: int) -> None:
        if not self._images or k >= len(self._images):
            return
        h = self._images[k]
        if h is not self._shown:
            if self._shown is not None:
                self._shown.visible = False
            h.visible = True
            self._shown = h
        if self._mode == "flow" and self.showing:
            self.plan_view.show_frame(k)
        if self.frame_slider.value != k:
            self.frame_slider.value = k

    def _from_slider(self) -> None:
        k = int(self.frame_slider.value)
        if self._images and (self.player.frame != k or not self.player.playing):
            self.player.seek(k)

    def _attempt(self, md: viser.GuiMarkdownHandle, busy: str, action, title: str):
        """``action()`` with ``md`` saying ``busy`` meanwhile; on a failure ``md`` is cleared,
        the error shown under ``title``, and None returned."""
        self.error_md.visible = False
        md.content = busy
        try:
            return action()
        except Exception as e:
            md.content = ""
            self._error(title, e)
            return None

    def _error(self, title: str, e: Exception) -> bool:
        expected = isinstance(e, (ValueError, PlanningError, OSError, MetaWorldError))
        self.errors.show(title, e, self.error_md, expected=expected)
        return False

    def close(self) -> None:
        self.player.close()
        self.session.close()
