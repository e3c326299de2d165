"""The planning panels of one tab: skill, flow animation, live tuning, MuJoCo playback, plan file.

:class:`PlanPanels` draws what the tab's :class:`~app.session.Session` holds after planning
and turns the tuning controls into session calls:

- **Skill**: every skill's probability as a bar, the chosen one marked; a warning when the
  instruction fits no skill.
- **Flow**: the denoising steps (each step's decoded flow) and the final flow's 32 frames as
  tracks on the camera image; every image is sent once per plan and played by toggling its
  visibility. The 3D view shows the same frames as lifted keypoints.
- **Tuning**: λ, prior on/off, the template (any skill's), its scale, and the flow sample —
  each change re-solves the lifting from the same flows (no re-sampling), redraws it, then
  re-plans the motion.
- **Playback**: run the plan in MuJoCo (headless); the 3D robot replays the simulated body
  poses with a timeline; the verdict is the task's physical predicate. *Run until seen done*
  closes the loop (:mod:`app.closed_loop`): each attempt is listed with what the camera saw
  after it, and all of them replay on one timeline.
- **Plan file**: download the plan record as JSON, or open one (a file, or a planning worker's
  answer).

The tab's callbacks here (tuning, Run, opening a plan) take the tab's lock, shared with
:class:`~app.panels.Panels`, so a re-solve never redraws over a plan being drawn; failures go to
the tab's :class:`~app.error_display.ErrorDisplay`.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np
import viser

from app.closed_loop import MAX_REPLANS, Attempt
from app.error_display import ErrorDisplay
from app.image_pool import ImagePool
from app.image_view import draw_samples, draw_track_frames, draw_tracks, sample_grid, sample_tiles
from app.limits import check_upload
from app.markdown import md_escape
from app.plan_view import PATH_COLOURS, LiftGlyphs, PlanView
from app.player import Player
from app.scene_view import SceneView
from app.session import Session
from robot.names import SKILLS
from sadiff_core.lifting.lift import LiftSettings
from sadiff_core.model.config import SKILL_PROMPTS
from sadiff_core.plan import Plan
from sadiff_core.planner import PlanningError

# Words, not glyphs: a symbol such as ▶ or ❚❚ needs a font the operator may not have.
PLAY_FLOW, PLAY_DENOISING, PAUSE = "Play flow", "Play denoising", "Pause"

__all__ = ["PlanPanels", "skill_markdown"]

AUTO = "predicted"
BEST = "best"


def skill_markdown(probs: dict[str, float], chosen: str, min_prob: float, forced: bool = False, fit=None) -> str:
    """The skill probabilities as a markdown bar chart, the chosen skill in bold, a warning
    line when even the best is below ``min_prob``, and the scope model's nearest
    known instruction (``fit``, a :class:`~sadiff_core.language.scope.Fit`, or None)."""
    if not probs:
        return f"skill **{chosen}** (given with the flows)" if chosen else ""
    lines = ["| skill | probability | |", "|---|---|---|"]
    for s, p in sorted(probs.items(), key=lambda kv: -kv[1]):
        bar = "█" * int(round(20 * p)) or "·"
        name = f"**{s}**" if s == chosen else s
        lines.append(f"| {name} | `{bar}` | {100 * p:.1f} % |")
    best = max(probs.values())
    if forced:
        lines.append(f"\nSkill **{chosen}** chosen by the operator.")
    elif best < min_prob:
        lines.append(
            f"\n<span style='color:rgb(210,110,0)'><b>No known skill fits this instruction</b></span> "
            f"(best {100 * best:.0f} % < {100 * min_prob:.0f} %). Rephrase it, or choose the skill."
        )
    if fit is not None and fit.skill:
        near = "; ".join(f"*{md_escape(t)}* ({lab}, {sim:.2f})" for lab, t, sim in fit.neighbours[:3])
        lines.append(
            f"\nRead as *{md_escape(fit.action)}*; the closest known instructions: {near}. "
            f"In scope {100 * fit.in_scope:.0f} %."
        )
    return "\n".join(lines)


def understanding_markdown(boxes, skill: str, fit=None, p_sliding: float | None = None) -> str:
    """What the instruction was understood as: the objects and their roles, the skill, and
    why: the deciding words (the scope model's nearest known requests) and, for a part, how
    it looks (``p_sliding``: :attr:`sadiff_core.planner.Reading.p_sliding`)."""
    if not boxes:
        return ""

    def say(b):
        return f"the {md_escape(b.phrase or b.name)}"

    target = next((b for b in boxes if b.role == "target"), boxes[0])
    ref = next((b for b in boxes if b.role == "reference"), None)
    others = [b for b in boxes if b is not target and b is not ref]
    text = f"**Understood:** {skill or '(skill not read)'} — moves {say(target)}"
    if ref is not None:
        text += f" to {say(ref)}"
    if others:
        text += "; also named: " + ", ".join(say(b) for b in others)
    if fit is not None and fit.knn_probs:
        best = max(fit.knn_probs, key=fit.knn_probs.get)
        text += f". The words say {best} ({100 * fit.knn_probs[best]:.0f} % of the nearest known requests)"
    if p_sliding is not None:
        looks = "slides" if p_sliding >= 0.5 else "swings on a hinge"
        text += f". The {md_escape(target.phrase or target.name)} looks as if it {looks} ({100 * max(p_sliding, 1 - p_sliding):.0f} %)"
    return text + "."


class PlanPanels:
    """Skill, flow, tuning, playback and plan-file folders on a tab's GUI.

    Args:
        gui: the tab's GUI API. session: its state. scene_view: the episode's 3D view (the
            robot's bodies move there during playback). plan_view: the plan's 3D glyphs.
        notify: notification callback (title, body, colour) or None.
        send_file: ``client.send_file_download`` or None (no download button then).
        errors: the tab's error display (default: one on ``notify``).
        lock: the tab's lock (re-entrant), shared with the tab's other panels (default: a new one).
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        session: Session,
        scene_view: SceneView,
        plan_view: PlanView,
        notify: Callable[[str, str, str], None] | None = None,
        send_file: Callable[[str, bytes], None] | None = None,
        errors: ErrorDisplay | None = None,
        lock: threading.RLock | None = None,
    ) -> None:
        self.gui = gui
        self.session = session
        self.scene_view = scene_view
        self.plan_view = plan_view
        self.notify = notify
        self.errors = errors or ErrorDisplay(notify)
        self._lock = lock or threading.RLock()
        self.send_file = send_file
        self._tuning_quiet = False
        self._flow_images: list[viser.GuiImageHandle] = []
        self._sample_tiles: list[np.ndarray] = []  # (D, D, 3) per flow sample, drawn once per plan
        self._step_images: list[viser.GuiImageHandle] = []
        self._shown_image: viser.GuiImageHandle | None = None
        self._shown_sample: int | None = None
        self._camera_images: list[viser.GuiImageHandle] = []
        self._shown_camera: viser.GuiImageHandle | None = None
        self.last_resolve_ms: dict[str, float] = {}
        skills = list(SKILLS)  # the skills the templates are built for

        with gui.add_folder("Skill"):
            self.skill_md = gui.add_markdown("*Plan an instruction to see its skill.*")
        with gui.add_folder("Flow") as self.flow_folder:
            self.step_slider = gui.add_slider(
                "Denoising step",
                min=1,
                max=2,
                step=1,
                initial_value=2,
                disabled=True,
                hint="DDIM step whose decoded flow is shown (the last is the final flow)",
            )
            self.frame_slider = gui.add_slider(
                "Frame",
                min=0,
                max=31,
                step=1,
                initial_value=0,
                disabled=True,
                hint="Frame of the final flow (and of its 3D lifting)",
            )
            self.play_buttons = gui.add_button_group("Play", [PLAY_FLOW, PLAY_DENOISING, PAUSE])
            self.flow_md = gui.add_markdown("")
        with gui.add_folder("Tuning"):
            self.lam = gui.add_slider(
                "λ (prior weight)",
                min=0.0,
                max=10.0,
                step=0.1,
                initial_value=1.0,
                disabled=True,
                hint="Weight of the skill prior in the lifting (0 = the flow alone)",
            )
            self.use_prior = gui.add_checkbox(
                "Skill prior", True, disabled=True, hint="Lift with the trajectory prior φ"
            )
            self.template = gui.add_dropdown(
                "Template",
                [AUTO, *skills],
                initial_value=AUTO,
                disabled=True,
                hint="Whose trajectory template is the prior (predicted = the plan's skill)",
            )
            self.scale = gui.add_slider(
                "Prior scale",
                min=0.25,
                max=2.0,
                step=0.05,
                initial_value=1.0,
                disabled=True,
                hint="The prior's displacement from the start, times this",
            )
            self.sample = gui.add_dropdown(
                "Flow sample",
                [BEST],
                initial_value=BEST,
                disabled=True,
                hint="Which sampled flow to execute (best = best-lifting, with fallback)",
            )
            self.samples_image = gui.add_image(
                np.full((8, 8, 3), 235, np.uint8), label="all flow samples (#k)", format="jpeg", visible=False
            )
            self.sample_grid_image = gui.add_image(
                np.full((8, 8, 3), 235, np.uint8),
                label="each flow sample, with its lifting score",
                format="jpeg",
                visible=False,
            )
            self.tuning_md = gui.add_markdown("")
        with gui.add_folder("Playback") as self.playback_folder:
            self.execute_button = gui.add_button(
                "Run in MuJoCo",
                icon=viser.Icon.PLAYER_PLAY,
                disabled=True,
                hint="Execute the plan in the physics simulator and replay it",
            )
            self.replans = gui.add_number(
                "Re-plans",
                initial_value=3,
                min=1,
                max=MAX_REPLANS,
                step=1,
                hint="Closed loop: how many times to plan again from the camera where the goal is not seen met",
            )
            self.closed_loop_button = gui.add_button(
                "Run until seen done",
                icon=viser.Icon.REPEAT,
                disabled=True,
                hint="Run, look with the camera, re-plan from the new view until the goal is seen met",
            )
            self.attempts_md = gui.add_markdown("")
            self.timeline = gui.add_slider("Time (s)", min=0.0, max=1.0, step=0.04, initial_value=0.0, disabled=True)
            self.playback_play = gui.add_button("Play / pause", icon=viser.Icon.PLAYER_PAUSE, disabled=True)
            self.verdict_md = gui.add_markdown("")
        with gui.add_folder("Plan file", expand_by_default=False):
            self.download = gui.add_button(
                "Download plan (JSON)", icon=viser.Icon.DOWNLOAD, disabled=True, visible=send_file is not None
            )
            self.upload = gui.add_upload_button(
                "Open a plan (JSON)",
                icon=viser.Icon.UPLOAD,
                mime_type="application/json",
                hint="A plan downloaded from the studio or written by the benchmark",
            )
            self.plan_md = gui.add_markdown("")

        self._frame_pool = ImagePool(gui, self.flow_folder, self.flow_md.order - 0.5)
        self._step_pool = ImagePool(gui, self.flow_folder, self.flow_md.order - 0.5)
        self._camera_pool = ImagePool(gui, self.playback_folder, self.verdict_md.order + 0.5)
        self.flow_player = Player(self._on_flow_frame, fps=12.0, loop=True)
        self.step_player = Player(self._on_step, fps=4.0, loop=False)
        self.playback_player = Player(self._on_playback_frame, fps=25.0, loop=False)

        self.frame_slider.on_update(lambda _: self._from_slider(self.flow_player, self.frame_slider.value))
        self.step_slider.on_update(lambda _: self._from_slider(self.step_player, self.step_slider.value - 1))
        self.play_buttons.on_click(self._on_play_button)
        for control in (self.lam, self.use_prior, self.template, self.scale):
            control.on_update(lambda _: self.retune())
        self.sample.on_update(lambda _: self.retune(lift=False))
        self.execute_button.on_click(lambda _: self.execute())
        self.closed_loop_button.on_click(lambda _: self.run_closed_loop())
        self.timeline.on_update(
            lambda _: self._from_slider(self.playback_player, self._playback_index(self.timeline.value))
        )
        self.playback_play.on_click(lambda _: self.playback_player.toggle())
        self.download.on_click(lambda _: self._download())
        self.upload.on_upload(lambda _: self.open_plan_file(self.upload.value.name, self.upload.value.content))
        self.on_plan_opened: Callable[[], None] | None = None
        """Set by the tab: redraw the episode and detections after a plan file is opened."""
        self.on_executed: Callable[[], None] | None = None
        """Called after the plan ran in MuJoCo (once, or in the closed loop)."""
        self.on_retuned: Callable[[], None] | None = None
        """Called after a re-solve from the tuning controls succeeded (the tab's link follows it)."""
        self.on_playback_frame: Callable[[int], None] | None = None
        """Set by the tab: called with each playback frame shown (a sequence marks its step)."""

    # ------------------------------------------------------------ after planning
    def clear(self, message: str = "", keep_playback: bool = False) -> None:
        """Forget the drawn plan (a new episode, or a failed plan); ``keep_playback``: only the
        plan's drawings (another step of the same sequence is shown)."""
        for p in (self.flow_player, self.step_player):
            p.load(0)
        self._frame_pool.hide()
        self._step_pool.hide()
        self._flow_images, self._step_images, self._shown_image = [], [], None
        self._shown_sample = None
        self.plan_view.clear()
        self.samples_image.visible = self.sample_grid_image.visible = False
        self._sample_tiles = []
        self.skill_md.content = message or "*Plan an instruction to see its skill.*"
        for c in (
            self.step_slider,
            self.frame_slider,
            self.lam,
            self.use_prior,
            self.template,
            self.scale,
            self.sample,
            self.download,
        ):
            c.disabled = True
        self.flow_md.content = self.tuning_md.content = self.plan_md.content = ""
        if not keep_playback:
            self.playback_player.load(0)
            self._clear_camera()
            for c in (self.execute_button, self.closed_loop_button, self.timeline, self.playback_play):
                c.disabled = True
            self.verdict_md.content = self.attempts_md.content = ""

    def show_proposal_only(self, forced: bool = False) -> None:
        """The skill chart of a refused proposal (no flows drawn)."""
        prop = self.session.proposal
        if prop is not None:
            self.skill_md.content = skill_markdown(
                prop.skill_probs, "", self.session.config.min_skill_prob, forced, prop.fit
            )

    def show_lifting(self, forced: bool = False) -> None:
        """Draw the new plan's first half, before its motion exists: skill chart, flow images of
        the best-lifting sample, the lifting."""
        s = self.session
        prop, lifted = s.proposal, s.lifted
        if prop is None or lifted is None:
            return
        self.clear(keep_playback=s.playback is not None)  # another step of a run: its playback stays
        self.skill_md.content = (
            understanding_markdown(prop.boxes, prop.skill, prop.fit, prop.p_sliding)
            + "\n\n"
            + skill_markdown(prop.skill_probs, prop.skill, s.config.min_skill_prob, forced, prop.fit)
        )
        self._send_flow_images(lifted.best)
        self._quietly_set_tuning(len(prop.flows_px))
        self._draw_lifting()

    def show_plan(self, forced: bool = False) -> None:
        """Draw the session's plan: skill chart, flow images, lifting, motion; enable tuning.
        After :meth:`show_lifting` of the same plan only the motion (and, where the motion fell
        back to another sample, that sample's flow) is drawn."""
        s = self.session
        plan, prop = s.plan, s.proposal
        if plan is None or prop is None:
            return
        if self._shown_sample is None:
            self.show_lifting(forced)
        self._show_executed_sample()
        self._draw_motion()
        sequence = bool(s.stages)
        for c in (self.lam, self.use_prior, self.template, self.scale, self.sample):
            c.disabled = sequence  # a later step was planned on this one's outcome: re-plan to change it
        self.download.disabled = False
        if sequence:
            self.tuning_md.content = (
                "*A step of a sequence: each step was planned on the state the one before "
                "left, so tuning one would stale the rest; plan again to change it.*"
            )

    def _send_flow_images(self, sample: int) -> None:
        """Every frame of flow sample ``sample``, and every denoising step, as hidden images."""
        s = self.session
        prop = s.proposal
        rgb, px = s.view_rgb, s.config.model_px
        flow = prop.flows_px[sample]
        T = flow.shape[0]
        steps = [] if prop.intermediates_px is None else list(prop.intermediates_px[:, sample])
        self._shown_image = None
        # Drawn now (incrementally, cheap), each sent to the browser when first shown.
        frames = draw_track_frames(rgb, flow, px)
        self._flow_images = self._frame_pool.fill_lazy(
            T, frames.__getitem__, (f"flow · frame {t + 1} of {T}" for t in range(T))
        )
        self._step_images = self._step_pool.fill_lazy(
            max(0, len(steps) - 1),
            lambda k: draw_tracks(rgb, steps[k], T - 1, px),
            (f"denoising · step {k + 1} of {len(steps)}" for k in range(len(steps) - 1)),
        )
        self.frame_slider.max = T - 1
        self.frame_slider.disabled = False
        self.step_slider.max = max(2, len(steps))
        self.step_slider.value = max(2, len(steps))
        self.step_slider.disabled = len(steps) < 2
        self.flow_player.load(T)
        self.step_player.load(len(steps), frame=len(steps) - 1)
        self._show_image(self._flow_images[0])
        S = prop.flows_px.shape[0]
        self.samples_image.image = draw_samples(rgb, prop.flows_px, px, sample)  # once per plan or pick
        self.samples_image.visible = S > 1
        if not self._sample_tiles:  # once per plan: the tracks do not change with λ
            self._sample_tiles = sample_tiles(rgb, prop.flows_px, px, tile_px=rgb.shape[0])
        self.flow_md.content = (
            f"{S} sample{'s' * (S > 1)}, showing #{sample} · {T} frames · {len(steps)} denoising steps drawn"
        )
        self._shown_sample = sample

    def _show_image(self, handle: viser.GuiImageHandle | None) -> None:
        if handle is self._shown_image:
            return
        if handle is not None:
            self._frame_pool.ready(handle)
            self._step_pool.ready(handle)
        if self._shown_image is not None:
            self._shown_image.visible = False
        if handle is not None:
            handle.visible = True
        self._shown_image = handle

    def _quietly_set_tuning(self, n_samples: int) -> None:
        st = self.session.plan_config.lift
        self._tuning_quiet = True
        try:
            self.lam.value = float(st.lam)
            self.use_prior.value = bool(st.use_prior)
            self.template.value = st.prior_skill or AUTO
            self.scale.value = float(st.prior_scale)
            self.sample.options = [BEST] + [str(k) for k in range(n_samples)]
            self.sample.value = BEST
        finally:
            self._tuning_quiet = False

    def _draw_lifting(self) -> None:
        s = self.session
        lifted = s.lifted
        b = self._shown_sample if self._shown_sample is not None else lifted.best
        g = LiftGlyphs.from_lifting(
            lifted.points_base_m, lifted.T_base_rel[b], lifted.centroid_base_m[b], lifted.prior_base_m[b]
        )
        self.plan_view.show_lifting(g, frame=self.frame_slider.value)
        if len(self._sample_tiles) > 1:
            self.sample_grid_image.image = sample_grid(self._sample_tiles, lifted.score, b)
            self.sample_grid_image.visible = True
        res = lifted.residual_px[b]
        prior = (
            "off"
            if not np.all(np.isfinite(lifted.prior_base_m[b]))
            else (f"{100 * float(np.nanmean(lifted.prior_dist_m[b])):.1f} cm mean distance from φ")
        )
        self.tuning_md.content = (
            f"Sample #{b}: reprojection RMS {float(np.nanmean(res)):.2f} px mean, "
            f"{float(np.nanmax(res)):.2f} px worst; "
            f"prior {prior}; {int(np.sum(lifted.converged[b]))}/{len(res)} frames converged.  \n"
            f"Scores (lower is better): {', '.join(f'#{k} {v:.2f}' for k, v in enumerate(lifted.score))}  \n"
            f"<span style='color:rgb{PATH_COLOURS['lifted']}'>━ lifted path</span> · "
            f"<span style='color:rgb{PATH_COLOURS['prior']}'>━ prior φ</span> · "
            f"<span style='color:rgb{PATH_COLOURS['tcp']}'>━ end-effector</span>"
        )

    def _draw_motion(self) -> None:
        plan = self.session.plan
        self.plan_view.show_tcp_path(plan.T_base_tcp if plan is not None else None)
        if self.session.playback is None:  # a motion re-planned: its old playback is gone
            self.attempts_md.content = ""
            self.playback_player.load(0)
            self._clear_camera()
            self.timeline.disabled = self.playback_play.disabled = True
        if plan is None:
            return
        t = plan.timings_s
        stages = " · ".join(f"{k.replace('flow_', 'flow ')} {1000 * v:.0f} ms" for k, v in t.items())
        simulated = self.session.episode is not None
        if self.session.playback is None:  # (a sequence's steps keep the verdict of their run)
            self.verdict_md.content = _motion_verdict(plan, simulated)
        self.execute_button.disabled = not (plan.feasible and simulated)
        self.closed_loop_button.disabled = not (plan.feasible and simulated) or bool(self.session.sequence.stages)
        self.plan_md.content = f"plan `{plan.id[:12]}` · {stages}"

    # ------------------------------------------------------------ tuning
    @property
    def template_skill(self) -> str:
        """The Template picker's skill, "" for the predicted skill's template."""
        return "" if self.template.value == AUTO else str(self.template.value)

    def current_lift(self) -> LiftSettings:
        base = self.session.plan_config.lift
        return LiftSettings(
            lam=float(self.lam.value),
            use_prior=bool(self.use_prior.value),
            prior_sigma_m=base.prior_sigma_m,
            rotation_prior=base.rotation_prior,
            prior_sigma_rad=base.prior_sigma_rad,
            prior_skill=self.template_skill or None,
            prior_scale=float(self.scale.value),
            solver=base.solver,
        )

    def retune(self, lift: bool = True) -> bool:
        """Re-solve from the same flows with the tuning controls; redraw. Returns success."""
        if self._tuning_quiet or self.session.proposal is None:
            return False
        with self._lock:
            try:
                t0 = time.perf_counter()
                if lift:
                    self.session.relift(self.current_lift())
                    self.last_resolve_ms["lifting"] = 1000 * (time.perf_counter() - t0)
                    self._draw_lifting()
                t1 = time.perf_counter()
                sample = None if self.sample.value == BEST else int(self.sample.value)
                self.session.resolve_motion(sample)
                self.last_resolve_ms["motion"] = 1000 * (time.perf_counter() - t1)
                self._show_executed_sample()
                self._draw_motion()
                if self.on_retuned is not None:
                    self.on_retuned()
                return True
            except Exception as e:
                self._error("Re-solving failed", e)
                return False

    def _show_executed_sample(self) -> None:
        """Where the motion executes another sample than the one drawn (picked, or the
        fallback's), draw that sample's flow images and lifting instead."""
        best = self.session.plan.best
        if best != self._shown_sample:
            self._resend_flow(best)
            self._draw_lifting()

    def _resend_flow(self, sample: int) -> None:
        """Another sample is executed (picked, or the fallback's): its flow images replace the shown ones."""
        self._send_flow_images(sample)

    # ------------------------------------------------------------ animation
    def _from_slider(self, player: Player, k: int) -> None:
        if player.frame != k or not player.playing:
            player.seek(k)

    def _on_play_button(self, event) -> None:
        v = self.play_buttons.value
        if v == PAUSE:
            for p in (self.flow_player, self.step_player, self.playback_player):
                p.pause()
        elif v == PLAY_FLOW:
            self.step_player.pause()
            self._on_step(self.step_player.n_frames - 1)
            self.flow_player.play()
        elif v == PLAY_DENOISING:
            self.flow_player.pause()
            self.step_player.seek(0)
            self.step_player.play()

    def _on_flow_frame(self, t: int) -> None:
        if not self._flow_images:
            return
        if self.step_slider.value < self.step_slider.max:
            return  # a denoising step is shown; the flow's frames play once it reaches the end
        self._show_image(self._flow_images[t])
        self.plan_view.show_frame(t)
        if self.frame_slider.value != t:
            self.frame_slider.value = t

    def _on_step(self, k: int) -> None:
        """Show denoising step k (0-based); the last is the final flow at the current frame."""
        n = self.step_player.n_frames
        if n == 0:
            return
        if k >= n - 1 or k >= len(self._step_images):
            self._show_image(self._flow_images[self.flow_player.frame] if self._flow_images else None)
        else:
            self._show_image(self._step_images[k])
        if self.step_slider.value != k + 1:
            self.step_slider.value = k + 1

    # ------------------------------------------------------------ playback
    def execute(self) -> bool:
        """Run the plan in MuJoCo and start its replay. Returns success of the call (not of the task)."""
        with self._lock:
            self.execute_button.disabled = True
            try:
                self.session.execute()
            except Exception as e:
                self._error("Execution failed", e)
                self.execute_button.disabled = False
                return False
            self.execute_button.disabled = False
            self.show_playback()
            if self.on_executed is not None:
                self.on_executed()
            return True

    def run_closed_loop(self) -> bool:
        """Run the plan in the closed loop (:meth:`Session.run_closed_loop`), list its attempts and
        start the replay of all of them. Returns success of the call (not of the task)."""
        with self._lock:
            for c in (self.execute_button, self.closed_loop_button):
                c.disabled = True
            self.attempts_md.content = "*Running, looking, re-planning…*"
            try:
                attempts = self.session.run_closed_loop(int(self.replans.value))
            except Exception as e:
                self.attempts_md.content = ""
                self._error("The closed loop failed", e)
                return False
            finally:
                for c in (self.execute_button, self.closed_loop_button):
                    c.disabled = False
            self.clear(keep_playback=True)  # the last attempt's flows and motion replace the first's
            self.attempts_md.content = attempts_markdown(attempts)
            self.show_plan()
            self.show_playback()
            if self.on_executed is not None:
                self.on_executed()
            return True

    def show_playback(self) -> None:
        """Load the session's playback into the timeline, send its camera frames, start it."""
        pb = self.session.playback
        if pb is None:
            return
        F = len(pb.frame_time_s)
        self.timeline.max = float(np.round(pb.frame_time_s[-1], 2))
        self.timeline.step = float(np.round(np.median(np.diff(pb.frame_time_s)), 3)) if F > 1 else 0.04
        self.timeline.disabled = self.playback_play.disabled = False
        self.playback_player.fps = 1.0 / max(self.timeline.step, 1e-3)
        self.playback_player.load(F)
        self._send_camera_frames(pb.camera_rgb)
        self._on_playback_frame(0)
        verdict = (
            "<span style='color:rgb(30,150,60)'><b>Success</b></span>"
            if pb.success
            else "<span style='color:rgb(210,40,40)'><b>Failure</b></span>"
        )
        prog = ", ".join(f"{k} {v:.2f}" if isinstance(v, float) else f"{k} {v}" for k, v in pb.progress.items())
        self.verdict_md.content = (
            f"{verdict} by the task's physical predicate ({prog}). "
            f"Simulated {pb.frame_time_s[-1]:.1f} s in {pb.wall_s:.2f} s."
        )
        self.playback_player.play()

    def _clear_camera(self) -> None:
        self._camera_pool.hide()
        self._camera_images, self._shown_camera = [], None

    def _send_camera_frames(self, frames: np.ndarray | None) -> None:
        """The playback's camera images, each sent once, hidden; playback toggles them."""
        self._clear_camera()
        if frames is None:
            return
        self._camera_images = self._camera_pool.fill(frames, ["camera · playback"] * len(frames))

    def _playback_index(self, t_s: float) -> int:
        pb = self.session.playback
        if pb is None:
            return 0
        return int(np.clip(np.searchsorted(pb.frame_time_s, t_s), 0, len(pb.frame_time_s) - 1))

    def _on_playback_frame(self, k: int) -> None:
        pb = self.session.playback
        if pb is None or k >= len(pb.body_poses):
            return
        self.scene_view.show_body_poses(pb.body_poses[k])
        if self._camera_images:
            h = self._camera_images[min(k // pb.camera_every, len(self._camera_images) - 1)]
            if h is not self._shown_camera:
                if self._shown_camera is not None:
                    self._shown_camera.visible = False
                h.visible = True
                self._shown_camera = h
        if self.on_playback_frame is not None:
            self.on_playback_frame(k)
        t = float(np.round(pb.frame_time_s[k], 2))
        if abs(self.timeline.value - t) > 1e-6 and self.playback_player.playing:
            self.timeline.value = min(t, self.timeline.max)

    # ------------------------------------------------------------ plan file
    def _download(self) -> None:
        plan = self.session.plan
        if plan is None or self.send_file is None:
            return
        self.send_file(f"sadiff-plan-{plan.id[:12]}.json", plan.to_json().encode())

    def open_plan_file(self, name: str, content: bytes) -> bool:
        """Open an uploaded plan record; a malformed one is refused with what was wrong."""
        try:
            check_upload(name, content, self.session.config.max_upload_mib)
            plan = Plan.from_json(content.decode("utf-8"))
            self.show_plan_record(plan)
        except Exception as e:
            self._error(f"Could not open {name}", e, self.plan_md)
            return False
        self.plan_md.content = f"Opened `{name}` (plan `{plan.id[:12]}`, made {plan.created_utc})."
        return True

    def show_plan_record(self, plan: Plan) -> None:
        """Make a finished plan record (a file, or a planning worker's answer) the tab's plan
        and draw it, re-tunable from its flows. Raises what :meth:`Session.load_plan` raises."""
        with self._lock:
            self.session.load_plan(plan)
            if self.on_plan_opened is not None:
                self.on_plan_opened()
            self.clear()
            self.show_plan()

    def _error(self, title: str, e: Exception, *more: viser.GuiMarkdownHandle) -> None:
        """A failure of these panels, in the playback verdict (and ``more`` panels): a refusal
        (a bad file, a plan that cannot run) as its message, anything else with its type."""
        self.errors.show(title, e, self.verdict_md, *more, expected=isinstance(e, (ValueError, PlanningError)))

    def close(self) -> None:
        for p in (self.flow_player, self.step_player, self.playback_player):
            p.close()


def attempts_markdown(attempts: list[Attempt]) -> str:
    """The closed loop's attempts as a table: what the camera saw after each, and what followed."""
    rows = ["| attempt | the camera saw | then |", "|---|---|---|"]
    for k, a in enumerate(attempts):
        if a.outcome is None:
            seen, then = "—", md_escape(a.error)
        else:
            seen = md_escape(a.outcome.reason)
            if a.met:
                then = "goal seen met"
            elif k + 1 < len(attempts):
                nxt = attempts[k + 1].plan
                then = "re-planned from this view"
                if nxt is not None and a.plan is not None and nxt.skill != a.plan.skill:
                    then += f": the part did not give, so tried {SKILL_PROMPTS.get(nxt.skill, nxt.skill)}"
            elif not a.outcome.judged:
                then = "cannot be judged: stopped"
            else:
                then = "no re-plans left"
        took = f" ({a.planning_s:.1f} s to plan)" if a.planning_s else ""
        rows.append(f"| {a.index}{took} | {seen} | {then} |")
    ran = sum(a.outcome is not None for a in attempts)
    last = next((a for a in reversed(attempts) if a.outcome is not None), None)
    head = f"**Closed loop:** {ran} plan{'s' if ran != 1 else ''} run; the goal is " + (
        "**seen met**." if last is not None and last.met else "**not seen met**."
    )
    return head + "\n\n" + "\n".join(rows)


def _motion_verdict(plan: Plan, simulated: bool) -> str:
    """What the panel says of a planned motion before it runs."""
    if not plan.feasible:
        return "**Not executable:** " + "; ".join(plan.problems)
    text = f"Plan ready: {len(plan.q_rad)} ticks ({len(plan.q_rad) * plan.dt_s:.1f} s) on {plan.robot}."
    if plan.sweeps_area:
        text += " The instruction asks for its destination to be wiped: after the push, strokes sweep it."
    if plan.notes:
        text += " " + " ".join(n[0].upper() + n[1:] + "." for n in plan.notes)
    if not simulated:
        text += (
            " Planned on your own observation: there is no simulated scene to run it in; "
            "download the plan for your robot."
        )
    return text
