"""The studio: a viser server whose every tab gets its own session and panels."""

from __future__ import annotations

import itertools
import threading
import time
import weakref

import viser

from app.config import StudioConfig
from app.door import MIN_TOKEN_CHARS, Door, DoorConfig, DoorError, is_loopback
from app.gl_thread import GLThread
from app.heap import release_freed_heap
from app.metaworld_session import MetaWorldSession
from app.panels import Panels, metaworld_planner
from app.planner_service import PlannerService
from app.render_cache import RenderCache
from app.scene_source import check_episode_choice, episode_tasks
from app.session import Session
from app.share_link import LinkError, parse_link_query, tab_request
from sadiff_core.perception.detect import Detector

__all__ = ["StudioApp"]

CAMERA_LOOK_AT_M = (0.615, 0.228, 0.08)
CAMERA_POSITION_M = (1.968, -0.927, 1.147)
"""The 3D view's first camera: in front of the table's right corner, 1.1× as far back as it
was and moved 0.3 m to its right, so that the whole table, the robot and the camera's frustum
sit in the part of the view the panel leaves free."""


PANEL_ICONS = (
    "camera", "download", "folder-open", "layout-columns", "photo", "player-pause", "player-play",
    "repeat", "route", "search", "send", "stack-2", "upload",
)  # fmt: skip
"""Every icon a tab's panels show (``tests/test_app.py`` checks the list against ``app/``).

viser reads each icon from its zip of 5,000 the first time it is used (``viser._icons.
svg_from_icon``, cached by ``lru_cache``): about 40 ms each, half a second for a first tab.
The warm-up reads them once so that no tab pays for it."""


def read_panel_icons() -> None:
    """Fill viser's icon cache with :data:`PANEL_ICONS` (a private function of viser's; without
    it the icons are read as before, at the first tab)."""
    try:
        from viser._icons import svg_from_icon
    except ImportError:  # pragma: no cover - a later viser
        return
    for name in PANEL_ICONS:
        svg_from_icon(name)


class StudioApp:
    """SADiff Studio on ``config.host:config.port``.

    Each browser tab that connects gets a :class:`Session` (its episode and detections) and
    :class:`Panels` on its own ``client.gui`` / ``client.scene``; nothing per tab lives on the
    shared ``server.gui``. Call :meth:`stop` to shut down (or use it as a context manager).

    Args:
        config: studio settings (an unknown task or variant raises :class:`~scenes.task.TaskError`,
            a ``ValueError``).
        detector: the detector every tab uses (default: the grounding detector); plug a
            vision-language model in here.
    """

    def __init__(self, config: StudioConfig | None = None, detector: Detector | None = None) -> None:
        self.config = config or StudioConfig()
        self.detector = detector
        # Refused before the server starts, in the words the episode picker uses ("" = the first task).
        check_episode_choice(self.config.task or episode_tasks()[0], self.config.variant)
        if not self.config.token and not is_loopback(self.config.host):
            raise DoorError(
                f"--host {self.config.host} opens the studio to the network, where anyone who reaches the port "
                "could plan and forward plans to robots: give it an access token with --token-file FILE or "
                f"$SADIFF_STUDIO_TOKEN (at least {MIN_TOKEN_CHARS} characters), or bind 127.0.0.1"
            )
        self.gl = GLThread()
        self.planner = PlannerService(self.config.checkpoint)
        self.render_cache = RenderCache()
        self.warm_up_s: dict[str, float] = {}
        """Seconds the warm-up took: "load" (model, text encoder, templates), "plan" (the first
        tab's scene planned once); empty without one."""
        if self.config.warm_up:
            self.warm_up_s = self._warm_up()
        self.metaworld_planner = metaworld_planner(self.config)  # loaded when a tab first plans Meta-World
        self._lock = threading.Lock()
        self.tabs: dict[int, Panels] = {}
        self._opening: set[int] = set()  # clients whose tabs are being built (counted against max_tabs)
        self._gone: set[int] = set()  # … of which the page closed meanwhile
        self._tab_numbers = itertools.count(1)  # each tab's key in the sampler's queue
        self._robot_panels: weakref.WeakSet = weakref.WeakSet()  # every tab's, refreshed on Zenoh changes
        # With a token, viser listens on a loopback port of its own and the door where asked.
        behind_door = bool(self.config.token)
        self.server = viser.ViserServer(
            host="127.0.0.1" if behind_door else self.config.host,
            port=0 if behind_door else self.config.port,
            label="SADiff Studio",
            verbose=False,
        )
        self.door: Door | None = None
        if behind_door:
            self.door = Door(DoorConfig(self.config.host, self.config.port, self.server.get_port(), self.config.token))
        self.server.gui.configure_theme(
            control_width="large", show_share_button=False, show_logo=False, brand_color=(38, 110, 200)
        )
        self.server.scene.set_up_direction("+z")
        self.server.initial_camera.position = CAMERA_POSITION_M
        self.server.initial_camera.look_at = CAMERA_LOOK_AT_M
        self.zenoh = None
        self.executors = None
        self.planners = None
        if self.config.zenoh:
            self._open_zenoh()
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)

    def _warm_up(self, log=None) -> dict[str, float]:
        """Load the planner and plan the first tab's scene once, before the server listens.

        Best effort: a failure (no checkpoint, a scene that cannot be planned) is said in the
        terminal and the studio starts anyway; the tabs then report it at their first plan."""
        log = log or (lambda msg: print(f"SADiff Studio: {msg}", flush=True))
        cfg = self.config
        task = cfg.task or episode_tasks()[0]
        times: dict[str, float] = {}
        t = time.perf_counter()
        log(f"loading the flow model, the text encoder and the templates ({self.planner.checkpoint}) …")
        try:
            self.planner.load()
        except Exception as e:
            log(f"the flow model did not load, the tabs will say why at their first plan: {e}")
            return times
        read_panel_icons()
        times["load"] = time.perf_counter() - t
        log(f"loaded in {times['load']:.1f} s; planning {task} seed {cfg.seed} once to warm up …")
        t = time.perf_counter()
        session = Session(cfg, self.gl, self.detector, self.planner, self.render_cache)
        try:
            ep = session.load(task, cfg.seed, cfg.variant)
            steps = session.subtasks(ep.instruction)  # a compound scene: its first step
            session.plan_instruction(steps[0].instruction if steps else ep.instruction)
        except Exception as e:
            log(f"the warm-up plan failed ({type(e).__name__}: {e}); starting anyway")
        times["plan"] = time.perf_counter() - t
        log(f"warm in {times['load'] + times['plan']:.1f} s")
        return times

    def _open_zenoh(self) -> None:
        """Join Zenoh (loopback listener, or the configured file) and follow the executors."""
        from pathlib import Path

        from sadiff_core.remote.client import ExecutorClient
        from sadiff_core.remote.planner_worker import PlannerClient
        from sadiff_core.remote.zenoh_config import ZenohConfig

        zc = (
            ZenohConfig(file=Path(self.config.zenoh_config))
            if self.config.zenoh_config
            else ZenohConfig.loopback(self.config.zenoh_port, listen=True)
        )
        try:
            self.zenoh = zc.open()
        except Exception as e:
            self.server.stop()
            raise RuntimeError(f"could not join Zenoh ({zc.file or zc.listen}): {e}") from None
        self.executors = ExecutorClient(self.zenoh, on_change=self._on_remote_change)
        self.planners = PlannerClient(self.zenoh, on_change=self._on_remote_change)

    def _on_remote_change(self) -> None:
        with self._lock:
            panels = list(self._robot_panels)
        for r in panels:
            r.refresh()

    @property
    def port(self) -> int:
        """Where browsers connect: the door's port when there is one, else viser's."""
        return self.config.port if self.door is not None else self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://{self.config.host}:{self.port}"

    def new_tab(
        self,
        gui: viser.GuiApi,
        scene: viser.SceneApi,
        notify=None,
        send_file=None,
        link_host: str = "",
        link_query: str = "",
    ) -> Panels:
        """Build a tab's session and panels on the given GUI/scene APIs and load its first
        episode: the one ``link_query`` (a link's, :mod:`app.share_link`) names, else the default.
        ``link_host``: the address the browser reached the studio at, for the tab's own link."""
        panels = Panels(
            gui,
            scene,
            Session(self.config, self.gl, self.detector, self.planner, self.render_cache, next(self._tab_numbers)),
            self.config,
            notify,
            send_file,
            executors=self.executors,
            planners=self.planners,
            metaworld=MetaWorldSession(self.config, self.metaworld_planner),
            link_host=link_host,
        )
        try:
            if not link_query:
                panels.load_selected()
            else:
                panels.restore(parse_link_query(link_query))
        except LinkError as e:
            panels.load_selected()  # the default scene, then the reason (loading clears the error panel)
            panels.errors.show("Could not open the link", e, panels.error_md, expected=True)
        if panels.robots is not None:
            with self._lock:
                self._robot_panels.add(panels.robots)
        return panels

    def _close_tab(self, panels: Panels) -> None:
        """A tab whose page is gone: its Robots panel is refreshed no more, its panels close, and
        its buffers go back to the system rather than stay in an arena."""
        if panels.robots is not None:
            with self._lock:
                self._robot_panels.discard(panels.robots)
        panels.close()
        release_freed_heap()

    def _on_connect(self, client: viser.ClientHandle) -> None:
        def notify(title: str, body: str, colour: str) -> None:
            client.add_notification(title, body, color=colour, auto_close_seconds=8.0)

        cap = self.config.max_tabs
        with self._lock:
            full = cap and len(self.tabs) + len(self._opening) >= cap
            if not full:
                self._opening.add(client.client_id)
        if full:
            client.gui.add_markdown(
                f"**The studio has {cap} tabs open, its limit.** Close one of them and reload this page "
                "(the limit is `server.py --max-tabs`)."
            )
            return
        panels = None
        try:
            client.scene.configure_default_lights(cast_shadow=self.config.shadows)
            host, query = tab_request(self.server, client.client_id)
            panels = self.new_tab(client.gui, client.scene, notify, client.send_file_download, host, query)
        finally:
            # viser runs this callback on its thread pool without waiting for it, so the page may
            # have closed (and _on_disconnect run) while the tab was being built: such a tab is
            # closed here instead of being kept for a client that is gone.
            with self._lock:
                self._opening.discard(client.client_id)
                gone = client.client_id in self._gone
                self._gone.discard(client.client_id)
                if panels is not None and not gone:
                    self.tabs[client.client_id] = panels
            if panels is not None and gone:
                self._close_tab(panels)

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            panels = self.tabs.pop(client.client_id, None)
            if client.client_id in self._opening:
                self._gone.add(client.client_id)
        if panels is not None:
            self._close_tab(panels)

    def serve_forever(self) -> None:
        """Block until interrupted (Ctrl-C), then stop."""
        print(f"SADiff Studio at {self.url}", flush=True)
        try:
            while True:
                time.sleep(3600.0)
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()

    def stop(self) -> None:
        if self.door is not None:
            self.door.close()
        self.server.stop()
        if self.executors is not None:
            self.executors.close()
            self.planners.close()
        if self.zenoh is not None:
            self.zenoh.close()
        self.gl.close()

    def __enter__(self) -> "StudioApp":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
