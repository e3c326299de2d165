"""The GUI of one tab: episode picker, instruction box, detection results, camera image, and
the planning panels (:mod:`app.plan_panels`).

Built on a tab's own ``client.gui`` / ``client.scene`` (GUI on ``server.gui`` would be shared
by every tab). Every callback is a plain ``def`` (viser runs it on its thread pool) that calls
the tab's :class:`~app.session.Session` and then redraws; the panels decide nothing about the
scene or the plan (the session does, under its own lock). A tab lock of the panels' own makes
a session call and the redraw of its result one step, so two callbacks never draw over each
other. Failures go to the tab's one :class:`~app.error_display.ErrorDisplay` (an error panel
and a notification), never a dead page.
"""

from __future__ import annotations

import contextlib
import dataclasses
import threading
import time
from collections.abc import Callable

import numpy as np
import viser

from app.config import StudioConfig
from app.error_display import ErrorDisplay
from app.heap import release_freed_heap
from app.history import PlanHistory
from app.history_panel import HistoryPanel
from app.image_view import draw_boxes
from app.limits import LimitError, check_upload
from app.markdown import md_escape
from app.metaworld_panel import MetaWorldPanel
from app.metaworld_session import MetaWorldSession
from app.plan_panels import PlanPanels
from app.plan_view import PlanView
from app.robots_panel import RobotsPanel
from app.scene_source import check_episode_choice, episode_tasks
from app.scene_view import DetectionGlyph, SceneView
from app.session import Detection, LowConfidenceError, Session
from app.share_link import LinkError, TabState, link_for
from robot.names import SKILLS, VARIANTS
from sadiff_core.model.config import PLAN_SAMPLER, PLAN_STEPS, SAMPLERS
from sadiff_core.perception.detect import DetectionError
from sadiff_core.planner import OPENING_SKILLS, PlannerConfig, PlanningError

AUTO_SKILL = "auto (classifier)"
NO_PLAN = "*No plan: see the message above. Change the instruction or the scene and plan again.*"

__all__ = ["Panels", "Notify"]

Notify = Callable[[str, str, str], None]
"""notify(title, body, colour): show a transient message in the tab."""


class Panels:
    """One tab's GUI bound to its session.

    Args:
        gui, scene: the tab's GUI and scene APIs (``client.gui``, ``client.scene``).
        session: the tab's state.
        config: studio settings.
        notify: shows a notification in the tab (``client.add_notification``); None: panels only.
        send_file: ``client.send_file_download`` (plan download), or None.
        metaworld: the tab's Meta-World session (default: one planning with ``config.metaworld_checkpoint``).
        link_host: the address the tab's browser reached the studio at ("127.0.0.1:8080"), for
            its "Link to this tab" line ("": no link shown).
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        scene: viser.SceneApi,
        session: Session,
        config: StudioConfig,
        notify: Notify | None = None,
        send_file=None,
        executors=None,
        planners=None,
        metaworld: MetaWorldSession | None = None,
        link_host: str = "",
    ) -> None:
        self.gui = gui
        self.link_host = link_host
        self.session = session
        self.config = config
        self.notify = notify
        self.errors = ErrorDisplay(notify)
        self.view = SceneView(scene)
        self.plan_view = PlanView(scene)
        self._lock = threading.RLock()
        """The tab's: one callback's session call and redraw at a time (re-entrant: a plan
        redraws through callbacks of its own, and a picker set by code fires its callback)."""
        self._load_lock = threading.Lock()
        self._load_request = 0
        tasks = episode_tasks()  # the suite's, then the long-horizon scenes
        task = config.task or tasks[0]
        check_episode_choice(task, config.variant)

        with gui.add_folder("Episode"):
            self.task = gui.add_dropdown("Task", tasks, initial_value=task, hint="Task of the skill suite")
            self.seed = gui.add_number(
                "Seed",
                config.seed,
                min=0,
                max=config.max_seed,
                step=1,
                hint="Episode seed: object poses, distractors, light",
            )
            self.variant = gui.add_dropdown(
                "Variant",
                VARIANTS,
                initial_value=config.variant,
                hint="Evaluation setting (train = training distribution)",
            )
            self.episode_md = gui.add_markdown("")
            self.link_md = gui.add_markdown("", visible=bool(link_host))
            with gui.add_folder("Your own observation", expand_by_default=False):
                gui.add_markdown(
                    "An RGB-D frame of your own: a colour image, its registered depth and a "
                    "camera JSON (intrinsics, camera pose, the objects' phrases and boxes). "
                    "The format is in `docs/studio.md`; save an episode to see a sample."
                )
                self.obs_zip = gui.add_upload_button(
                    "Open observation (.zip)",
                    icon=viser.Icon.UPLOAD,
                    mime_type="application/zip",
                    hint="A zip of rgb.png, depth.png (or depth.npy) and camera.json",
                )
                self.obs_rgb = gui.add_upload_button("Colour image", icon=viser.Icon.PHOTO, mime_type="image/*")
                self.obs_depth = gui.add_upload_button(
                    "Depth (16-bit PNG or .npy)", icon=viser.Icon.STACK_2, mime_type="*/*"
                )
                self.obs_camera = gui.add_upload_button(
                    "Camera and objects (JSON)", icon=viser.Icon.CAMERA, mime_type="application/json"
                )
                self.obs_md = gui.add_markdown("")
                self.obs_save = gui.add_button(
                    "Save this episode as an observation", icon=viser.Icon.DOWNLOAD, visible=send_file is not None
                )
        with gui.add_folder("Instruction"):
            with gui.add_form(None) as self.form:
                self.instruction = gui.add_text("Instruction", "", hint="What the robot should do; Enter plans")
            self.skill = gui.add_dropdown(
                "Skill",
                [AUTO_SKILL, *SKILLS],
                initial_value=AUTO_SKILL,
                hint="Let the classifier choose the skill, or choose it yourself",
            )
            with gui.add_folder("Sampling", expand_by_default=False):
                self.samples = gui.add_slider(
                    "Samples",
                    min=1,
                    max=8,
                    step=1,
                    initial_value=4,
                    hint="Flows sampled; the best-lifting one is executed",
                )
                self.sampler = gui.add_dropdown(
                    "Sampler", SAMPLERS, initial_value=PLAN_SAMPLER, hint="DPM-Solver++ (fast) or DDIM"
                )
                self.steps = gui.add_slider("Sampler steps", min=2, max=50, step=1, initial_value=PLAN_STEPS)
                self.sample_seed = gui.add_number("Sampling seed", 0, min=0, max=2**31 - 1, step=1)
            self.plan_button = gui.add_button(
                "Plan", icon=viser.Icon.ROUTE, hint="Detect, sample the flow, lift it and plan the motion"
            )
            self.detect_button = gui.add_button(
                "Detect only", icon=viser.Icon.SEARCH, hint="Box the objects the instruction names"
            )
            self.progress = gui.add_progress_bar(0.0, animated=True, visible=False)
            self.status_md = gui.add_markdown("")
            self.error_md = gui.add_markdown("", visible=False)
            self.offer_button = gui.add_button(
                "Plan as …",
                icon=viser.Icon.ROUTE,
                visible=False,
                hint="Plan the refused instruction as its nearest reading",
            )
            self.steps_md = gui.add_markdown("", visible=False)
            self.step_pick = gui.add_dropdown(
                "Show step",
                ["1"],
                initial_value="1",
                visible=False,
                hint="Which step of the sequence the flow, lifting and motion show",
            )
            self.result_md = gui.add_markdown("")
        with gui.add_folder("Camera"):
            blank = np.full((config.display_px, config.display_px, 3), 235, dtype=np.uint8)
            self.image = gui.add_image(blank, label="front RGB-D camera · detected boxes", format="png")

        self.planning = PlanPanels(
            gui, session, self.view, self.plan_view, notify, send_file, errors=self.errors, lock=self._lock
        )
        self.robots = RobotsPanel(gui, session, executors, planners) if executors is not None else None
        self.metaworld = MetaWorldPanel(
            gui,
            self.view,
            self.plan_view,
            metaworld or MetaWorldSession(config, metaworld_planner(config)),
            config,
            self.errors,
            self._lock,
            on_open=self._after_metaworld_opened,
        )
        self.history = PlanHistory()
        self.history_panel = HistoryPanel(gui, self.history, self.plan_view, self._open_history_entry)
        self.planning.on_plan_opened = self._after_plan_opened
        self.planning.on_executed = self._after_run
        self.planning.on_playback_frame = self._on_playback_frame
        self._playing_step: int | None = None

        self.send_file = send_file
        self._obs_parts: dict[str, bytes] = {}
        self.obs_zip.on_upload(
            lambda _: self._within_cap(self.obs_zip.value) and self.open_observation_zip(self.obs_zip.value.content)
        )
        for key, button in (("rgb", self.obs_rgb), ("depth", self.obs_depth), ("camera", self.obs_camera)):
            button.on_upload(
                lambda _, key=key, button=button: (
                    self._within_cap(button.value) and self._observation_part(key, button.value.content)
                )
            )
        session.planning.on_wait = self._show_waiting
        self._busy_status = ""
        self.obs_save.on_click(lambda _: self._save_observation())
        self._offer: tuple[str, str] | None = None  # (instruction, skill) the offer button plans
        self.offer_button.on_click(lambda _: self._take_offer())

        self._quiet = False
        self.task.on_update(lambda _: self._quiet or self.load_selected())
        self.variant.on_update(lambda _: self._quiet or self.load_selected())
        self.seed.on_update(lambda _: self._quiet or self.load_selected())
        self.detect_button.on_click(lambda _: self.detect(self.instruction.value))
        self.plan_button.on_click(lambda _: self.plan(self.instruction.value))
        self.form.on_submit(lambda _: self.plan(self.instruction.value))
        self.step_pick.on_update(lambda _: self._quiet or self.show_step(int(self.step_pick.value) - 1))
        for control in (self.instruction, self.samples, self.sampler, self.steps, self.sample_seed):
            control.on_update(lambda _: self.update_link())
        self.planning.on_retuned = self._after_retune
        if self.robots is not None:
            self.robots.on_state = self._after_forwarded_state

    # ------------------------------------------------------------ history
    def _record_plan(self, retuned: bool = False) -> None:
        """Add the tab's new plan to its history and redraw the History folder."""
        plan = self.session.plan
        if plan is None:
            return
        entry = self.history.add(plan, self.planning.template_skill, retuned=retuned)
        self.history_panel.refresh(entry.number)

    def _after_retune(self) -> None:
        self._record_plan(retuned=True)
        self.update_link()

    def _after_run(self) -> None:
        """A plan ran in MuJoCo: its history entry says how it went."""
        s = self.session
        if s.plan is not None and s.playback is not None:
            verdict = "ran: success" if s.playback.success else "ran: failure"
            if self.history.mark(s.plan.id, verdict) is None:  # the closed loop's re-plan: a plan of its own
                self._record_plan()
                self.history.mark(s.plan.id, verdict)
            self.history_panel.refresh()

    def _after_forwarded_state(self, plan_id: str, state: str) -> None:
        if self.history.mark(plan_id, f"forwarded: {state}") is not None:
            self.history_panel.refresh()

    def _open_history_entry(self, number: int) -> None:
        """Show history entry ``number``'s plan again, re-tunable from its flows."""
        try:
            entry = self.history.get(number)
            self.planning.show_plan_record(entry.plan)
        except Exception as e:
            self.errors.show(f"Could not open plan #{number}", e, self.error_md, expected=isinstance(e, KeyError))
            return
        self.status_md.content = f"Showing plan #{number} of this tab's history."
        self.update_link()

    # ------------------------------------------------------------ links
    def tab_state(self) -> TabState:
        """What a link to this tab restores: its episode, instruction and sampling settings, and
        the tuning once a plan exists."""
        pp, tuned = self.planning, self.session.plan is not None
        return TabState(
            task=str(self.task.value),
            seed=int(self.seed.value),
            variant=str(self.variant.value),
            instruction=str(self.instruction.value),
            samples=int(self.samples.value),
            sampler=str(self.sampler.value),
            steps=int(self.steps.value),
            sample_seed=int(self.sample_seed.value),
            lam=float(pp.lam.value) if tuned else None,
            use_prior=bool(pp.use_prior.value) if tuned else None,
            template=pp.template_skill if tuned else None,
            prior_scale=float(pp.scale.value) if tuned else None,
        )

    def update_link(self) -> None:
        """Rewrite the "Link to this tab" line from the tab's state."""
        if self.link_host:
            url = link_for(self.link_host, self.tab_state())
            self.link_md.content = f"[Link to this tab]({url}): this scene, instruction and plan settings"

    def restore(self, state: TabState) -> bool:
        """Open ``state`` (a link's): its episode, instruction, sampling settings and tuning; Plan
        then makes the link's plan. Returns whether its scene was built and its instruction detected.

        Raises:
            LinkError: a state this studio cannot open (the tab is left as it was).
        """
        try:
            check_episode_choice(state.task, state.variant)
            if not 0 <= state.seed <= self.config.max_seed:
                raise LinkError(f"the link's seed must lie in 0…{self.config.max_seed}, got {state.seed}")
            if state.sampler is not None and state.sampler not in SAMPLERS:
                raise LinkError(f"the link's sampler must be one of {', '.join(SAMPLERS)}, got {state.sampler!r}")
            if state.template and state.template not in self.planning.template.options:
                raise LinkError(
                    f"the link's template must be one of {', '.join(self.planning.template.options[1:])}, "
                    f"got {state.template!r}"
                )
            for name, control in (("samples", self.samples), ("steps", self.steps)):
                v = getattr(state, name)
                if v is not None and not control.min <= v <= control.max:
                    raise LinkError(f"the link's {name} must lie in {control.min}…{control.max}, got {v}")
        except ValueError as e:
            raise LinkError(str(e)) from None
        self._quiet = True
        try:
            self.task.value, self.seed.value, self.variant.value = state.task, state.seed, state.variant
            for name, control in (
                ("samples", self.samples),
                ("sampler", self.sampler),
                ("steps", self.steps),
                ("sample_seed", self.sample_seed),
            ):
                if getattr(state, name) is not None:
                    control.value = getattr(state, name)
        finally:
            self._quiet = False
        if not self.load_selected():
            return False
        lift = self.session.plan_config.lift
        tuned = dataclasses.replace(
            lift,
            lam=lift.lam if state.lam is None else state.lam,
            use_prior=lift.use_prior if state.use_prior is None else state.use_prior,
            prior_skill=lift.prior_skill if state.template is None else (state.template or None),
            prior_scale=lift.prior_scale if state.prior_scale is None else state.prior_scale,
        )
        self.session.set_lift(tuned)
        if state.instruction:
            self.instruction.value = state.instruction
            ok = self.detect(state.instruction)
        else:
            ok = True
        self.update_link()
        return ok

    # ------------------------------------------------------------ actions
    def load_selected(self) -> bool:
        """Rebuild the episode from the pickers; then detect its own instruction. Returns success.

        Requests that arrive while one is being built collapse: only the newest is built
        (typing a seed digit by digit builds the final seed, not every prefix).
        """
        with self._load_lock:
            self._load_request += 1
            ticket = self._load_request
        with self._lock:
            if ticket != self._load_request:
                return False
            try:
                ep = self.session.load(self.task.value, self.seed.value, self.variant.value)
            except Exception as e:  # any failure of a task module must leave the page working
                self.errors.show("Could not build the episode", e, self.error_md)
                return False
            self.planning.clear()
            self._show_steps(None)
            self._draw_scene()
            self.image.image = self.session.display_rgb
            self.episode_md.content = _episode_markdown(self.session)
            self.instruction.value = ep.instruction
            return self.detect(ep.instruction)

    def _within_cap(self, upload) -> bool:
        """Whether an uploaded file (viser's ``UploadedFile``) is within the studio's size cap;
        a larger one is refused in the error panel, before it is decoded."""
        try:
            check_upload(upload.name, upload.content, self.config.max_upload_mib)
        except LimitError as e:
            self.errors.show("Upload refused", e, self.error_md, expected=True)
            return False
        return True

    def _observation_part(self, key: str, content: bytes) -> None:
        self._obs_parts[key] = content
        missing = [k for k in ("rgb", "depth", "camera") if k not in self._obs_parts]
        if missing:
            self.obs_md.content = f"Received {', '.join(sorted(self._obs_parts))}; still needed: {', '.join(missing)}."
            return
        parts, self._obs_parts = self._obs_parts, {}
        self.open_observation(parts["rgb"], parts["depth"], parts["camera"])

    def open_observation_zip(self, content: bytes) -> bool:
        """Open an observation zip (see :func:`sadiff_core.perception.observation_files.unzip_observation`)."""
        from sadiff_core.perception.observation_files import unzip_observation

        try:
            rgb, depth, camera = unzip_observation(content)
        except Exception as e:
            self.errors.show("Could not open the observation", e, self.error_md, expected=True)
            return False
        return self.open_observation(rgb, depth, camera)

    def open_observation(self, rgb: bytes, depth: bytes, camera: bytes) -> bool:
        """Replace the scene with an observation of one's own; a bad file is refused with the
        reason and the current scene stays. Returns success."""
        from robot.camera import ObservationError

        with self._load_lock:
            self._load_request += 1  # a picker change queued before this must not replace it
        with self._lock:
            try:
                loaded = self.session.load_observation(rgb, depth, camera)
            except ObservationError as e:
                self.errors.show("Could not open the observation", e, self.error_md, expected=True)
                return False
            except Exception as e:
                self.errors.show("Could not open the observation", e, self.error_md)
                return False
            self.planning.clear()
            self._show_steps(None)
            self._draw_scene()
            self.image.image = loaded.display_rgb
            names = ", ".join(o.phrase for o in loaded.objects)
            w_px, h_px = loaded.source["size"][:2]
            self.episode_md.content = (
                f"**Your observation** ({w_px}×{h_px} px) · robot `{loaded.robot}`  \nObjects: {md_escape(names)}"
            )
            self.obs_md.content = "Opened. Type an instruction naming its objects and press Plan."
            self.instruction.value = ""
            self.error_md.visible = False
            self.result_md.content = ""
            self.status_md.content = ""
            return True

    def _draw_scene(self) -> None:
        """Draw the tab's suite scene in the 3D view: the episode's meshes, or the observation's
        point cloud (either with the camera); it replaces a Meta-World episode shown there."""
        self.metaworld.showing = False
        ep, loaded = self.session.source.snapshot()[:2]
        if ep is not None:
            self.view.show_episode(
                ep.model, ep.data, *ep.camera(self.config.display_px, self.config.display_px), self.session.display_rgb
            )
        elif loaded is not None:
            obs = loaded.observation
            xyz, valid = obs.pixel_points_base()
            self.view.show_observation(
                xyz[valid], obs.rgb.reshape(-1, 3)[valid], loaded.display_K, obs.T_base_cam, loaded.display_rgb
            )

    def _reclaim_view(self) -> None:
        """The 3D view shows a Meta-World episode: draw the suite's scene there again (before
        the suite's detections or plan are drawn on it)."""
        if self.metaworld.showing:
            self._draw_scene()
            self.episode_md.content = _episode_markdown(self.session) if self.session.episode is not None else ""

    def _after_metaworld_opened(self) -> None:
        """A Meta-World episode took over the 3D view: the suite's plan and boxes leave it."""
        self.planning.clear()
        self._show_steps(None)
        self.episode_md.content = (
            "*The 3D view shows the Meta-World episode.* Detect or plan here to return to this scene."
        )

    def close(self) -> None:
        """The tab closed: its waiting plan leaves the sampler's queue; stop its players and
        its Meta-World worker."""
        self.session.close()
        self.planning.close()
        self.metaworld.close()

    def _show_waiting(self, ahead: int) -> None:
        """The status line while the tab's plan waits for the sampler (other tabs are planning);
        back to the plan's own once it is served (``ahead`` 0)."""
        if ahead == 0:
            self.status_md.content = self._busy_status
            return
        plans = "plan" if ahead == 1 else "plans"
        self.status_md.content = f"Waiting: {ahead} {plans} ahead of this tab's (other tabs are planning)…"

    def _save_observation(self) -> None:
        try:
            data = self.session.export_observation()
        except Exception as e:
            self.errors.show("Could not save the observation", e, self.error_md, expected=isinstance(e, PlanningError))
            return
        ep = self.session.episode
        self.send_file(f"sadiff-observation-{ep.task.name}-{ep.seed}.zip", data)

    def detect(self, instruction: str) -> bool:
        """Detect the objects of ``instruction`` and draw them; errors go to the error panel. Returns success."""
        self.detect_button.disabled = True
        try:
            with self._lock:
                self._reclaim_view()
                try:
                    dets, subtasks = self.session.detect_steps(instruction)
                except DetectionError as e:
                    self.errors.show("Detection failed", e, self.error_md, expected=True)
                    self.result_md.content = ""
                    self._draw([])
                    return False
                except Exception as e:
                    self.errors.show("Detection failed", e, self.error_md)
                    return False
                self._show_steps(subtasks)  # a compound instruction: its steps, before planning
                self.error_md.visible = False
                self.error_md.content = ""
                self.result_md.content = _detections_markdown(dets, self.session.config.model_px)
                self._draw(dets)
                return True
        finally:
            self.detect_button.disabled = False

    def _planner_config(self) -> PlannerConfig:
        return PlannerConfig(
            n_samples=int(self.samples.value),
            steps=int(self.steps.value),
            sampler=str(self.sampler.value),
            seed=int(self.sample_seed.value),
            return_intermediates=True,
            lift=self.session.plan_config.lift,
        )

    def plan(self, instruction: str) -> bool:
        """Plan ``instruction`` with the sampling settings and draw everything; a compound
        instruction is decomposed and its steps planned and run in turn. Returns success."""
        skill = None if self.skill.value == AUTO_SKILL else self.skill.value
        with self._lock:
            self._reclaim_view()
        self._show_steps(None)
        if skill is None:
            subtasks = self.session.subtasks(instruction)  # a compound instruction: its steps in turn
            if subtasks is not None:
                return self.plan_steps(instruction, subtasks)
        if self.robots is not None and self.robots.plan_remotely:
            return self._plan_on_worker(instruction, skill)
        cfg = self._planner_config()
        with self._busy(10.0, "Planning: detection, skill and flow sampling…", "*Planning…*"):
            with self._lock:
                try:
                    plan = self.session.plan_instruction(
                        instruction, cfg, skill=skill, on_lifted=lambda: self._draw_lifted(skill is not None)
                    )
                except (DetectionError, LowConfidenceError, PlanningError) as e:
                    self.errors.show("Could not plan", e, self.error_md, expected=True)
                    self._after_plan_failure(e)
                    return False
                except Exception as e:
                    self.errors.show("Planning failed", e, self.error_md)
                    self._after_plan_failure(e)
                    return False
                self.error_md.content = ""
                self.offer_button.visible = False
                self.planning.show_plan(forced=skill is not None)
                total = sum(v for k, v in plan.timings_s.items() if k != "flow_total_s")
                self.status_md.content = (
                    f"Planned **{plan.skill}** for the *{md_escape(plan.target_phrase)}* in {total:.2f} s."
                )
                self._record_plan()
                self.update_link()
                return True

    @contextlib.contextmanager
    def _busy(self, progress: float, status: str, placeholder: str):
        """The tab while it plans: Plan and Detect off, the progress bar at ``progress``, the
        status line, the plan panels cleared to ``placeholder``; all restored after, the
        Robots panel refreshed and freed memory handed back."""
        self.plan_button.disabled = self.detect_button.disabled = True
        self.progress.visible = True
        self.progress.value = progress
        self.status_md.content = self._busy_status = status
        self.planning.clear(placeholder)
        try:
            yield
        finally:
            # A plan that failed or was refused leaves no "Planning…" behind in any folder.
            if self.planning.skill_md.content == placeholder:
                self.planning.skill_md.content = NO_PLAN
            if self.status_md.content == status:
                self.status_md.content = ""
            self.progress.visible = False
            self.plan_button.disabled = self.detect_button.disabled = False
            if self.robots is not None:
                self.robots.refresh()
            release_freed_heap()

    def _plan_on_worker(self, instruction: str, skill: str | None) -> bool:
        """Send the instruction and the episode's scene (or one's own observation, its files)
        to a Zenoh planning worker and show the plan it returns (re-tunable here from its
        flows, like an opened plan file)."""
        from sadiff_core.remote.planner_worker import RemotePlanningError

        with self._busy(30.0, "Planning on a Zenoh planning worker…", "*Planning on a worker…*"):
            try:
                req = self.session.worker_request(instruction, self._planner_config(), skill)
                t = time.perf_counter()
                plan, worker = self.robots.planners.plan(req)
                self.planning.show_plan_record(plan)  # under the tab's lock
                self.error_md.content = ""
                self.error_md.visible = False
                self.status_md.content = (
                    f"Planned **{plan.skill}** for the *{md_escape(plan.target_phrase)}* "
                    f"on worker `{worker}` "
                    f"in {time.perf_counter() - t:.2f} s."
                )
                self._record_plan()
                return True
            except (ValueError, RemotePlanningError, PlanningError) as e:
                self.errors.show("Could not plan", e, self.error_md, expected=True)
                return False
            except Exception as e:
                self.errors.show("Planning on a worker failed", e, self.error_md)
                return False

    def plan_steps(self, instruction: str, subtasks: list) -> bool:
        """Plan and run ``subtasks`` in sequence (:meth:`Session.plan_sequence`), drawing each
        step as it is done, then play the whole run. Returns whether every step was planned."""
        n = len(subtasks)

        def on_stage(k: int) -> None:
            s = self.session
            self.progress.value = 5.0 + 90.0 * (k + 1) / n
            self._show_steps(subtasks)
            if s.stages[k].plan is not None:
                s.show_stage(k)
                self._redraw_step()
            if k + 1 < n:
                self.status_md.content = f"Step {k + 1} of {n} done; planning step {k + 2} on the state it left…"

        with self._busy(
            5.0, f"Decomposed into {n} steps; planning step 1 on the scene as it is…", "*Planning step 1…*"
        ):
            self.error_md.visible = False
            self._show_steps(subtasks)
            with self._lock:
                try:
                    stages = self.session.plan_sequence(
                        instruction, subtasks, self._planner_config(), on_stage=on_stage
                    )
                except Exception as e:
                    self.errors.show("Planning the steps failed", e, self.error_md)
                    self._after_plan_failure(e)
                    return False
                s = self.session
                self._show_steps(subtasks)
                failed = next((k for k, st in enumerate(stages) if st.error), None)
                if failed is not None:
                    self.errors.show(
                        f"Step {failed + 1} could not be done",
                        Exception(stages[failed].error),
                        self.error_md,
                        expected=True,
                    )
                if s.plan is not None:
                    self._redraw_step()
                    self.planning.show_playback()
                ran = sum(st.executed for st in stages)
                self.status_md.content = f"Planned and ran {ran} of {n} steps, each on the state the one before left."
                return failed is None

    def show_step(self, k: int) -> bool:
        """Show step ``k`` of the sequence: its detections, flow, lifting and motion (the
        playback of the whole run stays)."""
        with self._lock:
            try:
                self.session.show_stage(k)
            except PlanningError as e:
                self.errors.show("Cannot show that step", e, self.error_md, expected=True)
                return False
            self._redraw_step()
            self._show_steps([st.subtask for st in self.session.stages])
            return True

    def _redraw_step(self) -> None:
        """Draw the shown step's plan and detections; the sequence's playback stays."""
        self.planning.clear(keep_playback=True)
        self.planning.show_plan()
        self._draw(self.session.detections)

    def _show_steps(self, subtasks: list | None) -> None:
        """The steps table (None: hide it and the step picker)."""
        if not subtasks:
            self.steps_md.visible = self.step_pick.visible = False
            self.steps_md.content = ""
            return
        s = self.session
        stages = s.stages if len(s.stages) == len(subtasks) else []
        labels = {o.name: o.phrase for o in s.objects}
        self.steps_md.content = steps_markdown(subtasks, stages, s.shown_stage, self._playing_step, labels)
        self.steps_md.visible = True
        planned = [str(k + 1) for k, st in enumerate(stages) if st.plan is not None]
        self._quiet = True
        try:
            if planned:
                self.step_pick.options = planned
                self.step_pick.value = str((s.shown_stage or 0) + 1) if s.shown_stage is not None else planned[-1]
            self.step_pick.visible = len(planned) > 1
        finally:
            self._quiet = False

    def _on_playback_frame(self, k: int) -> None:
        stages = self.session.stages
        step = next((i for i, st in enumerate(stages) if st.frames[0] <= k < st.frames[1]), None)
        if stages and step != self._playing_step:
            self._playing_step = step
            self._show_steps([st.subtask for st in stages])

    def _draw_lifted(self, forced: bool) -> None:
        """The plan's first half (detections, skill, flows, lifting) while its motion is planned."""
        self.progress.value = 60.0
        self.status_md.content = "Planning the motion (grasp and IK)…"
        self.error_md.visible = False
        self.result_md.content = _detections_markdown(self.session.detections, self.session.config.model_px)
        self._draw(self.session.detections)
        if self.session.episode is not None:
            self.view.update_poses(self.session.episode.data)
        self.planning.show_lifting(forced)

    def _after_plan_opened(self) -> None:
        """A plan file rebuilt its episode (or was made on the observation shown): show that
        scene, its pickers and the plan's boxes."""
        s = self.session
        ep = s.episode
        if ep is not None:
            with self._load_lock:
                self._load_request += 1  # the picker updates below must not rebuild the episode again
            self._quiet = True
            try:
                self.task.value, self.seed.value, self.variant.value = ep.task.name, ep.seed, ep.variant
            finally:
                self._quiet = False
            self.episode_md.content = _episode_markdown(s)
        self._draw_scene()
        self.instruction.value = s.instruction
        self.error_md.visible = False
        self.result_md.content = _detections_markdown(s.detections, s.config.model_px)
        self._draw(s.detections)

    def _take_offer(self) -> None:
        if self._offer is None:
            return
        instruction, skill = self._offer
        self.offer_button.visible = False
        self.skill.value = skill
        self.instruction.value = instruction
        self.plan(instruction)

    def _after_plan_failure(self, e: Exception) -> None:
        self.status_md.content = ""
        self.offer_button.visible = False
        fit = getattr(e, "fit", None)
        dets = sorted(self.session.detections, key=lambda d: {"target": 0, "reference": 1}.get(d.box.role, 2))
        # The reading must be plannable: an opening names one object, the others two.
        enough = len(dets) >= (1 if fit is not None and fit.skill in OPENING_SKILLS else 2)
        if fit is not None and fit.skill and dets and enough:
            names = " → ".join(f"the {d.label}" for d in dets[:2])
            self._offer = (self.instruction.value, fit.skill)
            self.offer_button.label = f"Plan as {fit.skill} on {names}"
            self.offer_button.visible = True
        if isinstance(e, LowConfidenceError):
            self.planning.show_proposal_only()
            self._draw(self.session.detections)
        elif isinstance(e, DetectionError):
            self.result_md.content = ""
            self._draw([])

    # ------------------------------------------------------------ drawing
    def _draw(self, dets: list[Detection]) -> None:
        rgb = self.session.view_rgb
        if rgb is None:
            return
        over = draw_boxes(rgb, [d.box for d in dets], [d.label for d in dets], self.config.model_px)
        self.image.image = over
        self.view.set_camera_image(over)
        self.view.show_detections(
            [DetectionGlyph(d.label, d.lo_m, d.hi_m, d.points_base) for d in dets if d.lo_m is not None]
        )


def metaworld_planner(config: StudioConfig):
    """The Meta-World flow model's service (loaded on first use), for a tab of its own."""
    from app.planner_service import PlannerService

    return PlannerService(config.metaworld_checkpoint, get_one=METAWORLD_GET_ONE)


METAWORLD_GET_ONE = (
    "the repository ships checkpoints/metaworld_flow, or train one with `sadiff-metaworld generate` "
    "and `sadiff-train` (README: Meta-World)"
)


def _episode_markdown(session: Session) -> str:
    ep = session.episode
    if ep is None:
        return ""
    objs = ", ".join(f"{o.phrase} *({o.role})*" for o in ep.layout.objects)
    return f"**{ep.task.name}** · skill `{ep.task.skill}` · robot `{ep.robot.name}`  \nObjects: {objs}"


def steps_markdown(
    subtasks: list, stages: list, shown: int | None, playing: int | None, labels: dict[str, str] | None = None
) -> str:
    """The decomposed steps as a table: skill, objects, the sentence planned, and how it went.

    Args:
        stages: the stages planned so far (the rest show as pending). shown, playing: the step
            whose plan is drawn and the one the playback is in. labels: object name → phrase.
    """
    labels = labels or {}
    lines = [
        "**Steps** (planned in order, each on the state the one before left)",
        "",
        "| # | skill | objects | planned as | status |",
        "|---|---|---|---|---|",
    ]
    for k, st in enumerate(subtasks):
        objs = labels.get(st.target, st.target)
        if st.reference:
            objs += f" → {labels.get(st.reference, st.reference)}"
        if k < len(stages):
            g = stages[k]
            if g.error:
                status = f"failed: {md_escape(g.error[:120])}"
            elif g.executed:
                status = "ran" + {True: " · goal met", False: " · goal not met", None: ""}[g.goal_met]
                if len(g.attempts) > 1:
                    status += f" · {len(g.attempts)} plans"
            elif g.plan is not None:
                status = "planned"
            else:
                status = "—"
        else:
            status = "…"
        mark = " (playing)" if k == playing else ""
        num = f"**{k + 1}**" if k == shown else str(k + 1)
        why = "" if st.why == "as written" else f" *({md_escape(st.why)})*"
        lines.append(
            f"| {num}{mark} | {st.skill or 'classifier'} | {md_escape(objs)} | "
            f"{md_escape(st.instruction)}{why} | {status} |"
        )
    return "\n".join(lines)


def _detections_markdown(dets: list[Detection], model_px: int) -> str:
    lines = [
        f"**{len(dets)} detected** (boxes in {model_px}×{model_px} px; centres in the base frame, m)",
        "",
        "| # | object | phrase | box x0,y0,x1,y1 | centre x,y,z |",
        "|---|---|---|---|---|",
    ]
    for i, d in enumerate(dets, 1):
        box = ",".join(f"{v:.0f}" for v in d.box.xyxy_px)
        c = "—" if d.centre_m is None else ",".join(f"{v:.3f}" for v in d.centre_m)
        lines.append(f"| {i} | {d.label} | {md_escape(d.box.phrase)} | {box} | {c} |")
    return "\n".join(lines)
