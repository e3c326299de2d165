"""Settings of the studio (the viser app): where it listens, what it shows first, image sizes."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from sadiff_core.perception.detect import DetectorConfig

PERCEPTIONS = ("privileged", "observed")
"""How a suite scene's frames may be perceived (:attr:`StudioConfig.perception`)."""
DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "sadiff_flow"
"""The shipped flow model."""
DEFAULT_METAWORLD_CHECKPOINT = DEFAULT_CHECKPOINT.parent / "metaworld_flow"
"""The shipped Meta-World flow model (``sadiff-metaworld``)."""

__all__ = ["StudioConfig"]


@dataclass(frozen=True)
class StudioConfig:
    """Everything the studio needs to start.

    Attributes:
        host: address to bind; loopback by default (viser's own default, 0.0.0.0, would
            expose the studio to the network).
        port: TCP port (viser moves to the next free one if it is taken).
        task, seed, variant: the episode a new tab opens on; ``task`` empty = the first
            registered task.
        model_px: side of the square observation the pipeline sees (the model's 128 × 128);
            detection and its 3D boxes run on it.
        display_px: side of the camera image shown in the panel; it is rendered at this size
            (crisper than upscaling) and the model-resolution boxes are scaled onto it.
        max_seed: largest seed the seed box accepts.
        detector: settings of the grounding detector.
        shadows: whether the 3D view's lights cast shadows (off: several times cheaper to draw
            where the browser renders WebGL in software).
        box_trim_frac: fraction of a detection's depth points trimmed at each end per axis
            before its 3D box is taken (edge pixels mix object and background depth).
        checkpoint: the flow model (its templates beside it).
        min_skill_prob: below this classifier probability for its best skill an instruction is
            refused as fitting no known skill (unless the operator picks the skill).
        playback_every_ticks: a playback frame every this many 10 ms control ticks.
        camera_every_frames: a camera image of the playback every this many playback frames
            (each is sent to the browser once).
        decomposer_url: base URL of an OpenAI-compatible endpoint that decomposes compound
            instructions (``http://127.0.0.1:8000/v1``); "" (default): the offline rule-based
            decomposer. decomposer_model: the model name sent to it.
        zenoh: join Zenoh to forward plans to executors (off: the studio works alone).
        zenoh_port: the loopback port the studio listens on for executors and planners.
        zenoh_config: a Zenoh JSON5 configuration file instead (TLS, authentication; see
            ``docs/zenoh.md``).
        metaworld_checkpoint: the Meta-World flow model (its templates beside it) the
            Meta-World panel plans with.
        metaworld_frame_every: a camera image of a Meta-World run every this many
            environment steps (each is rendered in the worker and sent to the browser once).
        perception: how a suite scene's frames are perceived: "privileged" (default: boxes and
            masks from the simulator's segmentation) or "observed" (a detector's noisy boxes and
            masks from depth inside them, as ``sadiff-eval --perception observed``; one's own
            observations always are).
        warm_up: before the server listens, load the flow model, the text encoder and the
            templates and plan the first tab's scene once (progress in the terminal), so a
            tab's first plan costs what any plan costs. Off: they load at the first plan.
        max_tabs: tabs open at once; a tab beyond it gets a message and no session (0: no cap).
        max_plans_per_minute: plans a tab may start in any minute (0: no cap); the sampler
            serves the tabs in turn either way.
        max_upload_mib: largest file a tab may upload (an observation, its parts, a plan record).
        token: the access token (≥ 16 characters) a browser must give before it gets the page
            and a session (:mod:`app.door`); required when ``host`` is not a loopback address,
            optional on loopback ("": none).
    """

    host: str = "127.0.0.1"
    port: int = 8080
    task: str = ""
    seed: int = 0
    variant: str = "train"
    model_px: int = 128
    display_px: int = 384
    max_seed: int = 100_000
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    shadows: bool = True
    box_trim_frac: float = 0.02
    checkpoint: str = str(DEFAULT_CHECKPOINT)
    min_skill_prob: float = 0.5
    playback_every_ticks: int = 4
    camera_every_frames: int = 3
    decomposer_url: str = ""
    decomposer_model: str = "default"
    zenoh: bool = False
    zenoh_port: int = 7447
    zenoh_config: str = ""
    perception: str = "privileged"
    metaworld_checkpoint: str = str(DEFAULT_METAWORLD_CHECKPOINT)
    metaworld_frame_every: int = 5
    warm_up: bool = True
    max_tabs: int = 16
    max_plans_per_minute: int = 30
    max_upload_mib: float = 32.0
    token: str = field(default="", repr=False)

    def __post_init__(self) -> None:
        if self.perception not in PERCEPTIONS:
            raise ValueError(f"perception must be one of {', '.join(PERCEPTIONS)}, got {self.perception!r}")
        if not 1 <= self.port <= 65535:
            raise ValueError(f"port must lie in 1…65535, got {self.port}")
        if not self.host:
            raise ValueError("host must be an address such as 127.0.0.1")
        if not 0 <= self.seed <= self.max_seed:
            raise ValueError(f"seed must lie in 0…{self.max_seed}, got {self.seed}")
        for label, px in (("model_px", self.model_px), ("display_px", self.display_px)):
            if not 32 <= px <= 960:
                raise ValueError(f"{label} must lie in 32…960 pixels, got {px}")
        if not 0.0 <= self.box_trim_frac < 0.5:
            raise ValueError(f"box_trim_frac must lie in [0, 0.5), got {self.box_trim_frac}")
        if not 0.0 <= self.min_skill_prob < 1.0:
            raise ValueError(f"min_skill_prob must lie in [0, 1), got {self.min_skill_prob}")
        if not 1 <= self.playback_every_ticks <= 100:
            raise ValueError(f"playback_every_ticks must lie in 1…100, got {self.playback_every_ticks}")
        if self.decomposer_url and not self.decomposer_url.startswith(("http://", "https://")):
            raise ValueError(f"decomposer_url must be an http(s) URL, got {self.decomposer_url!r}")
        if not 1 <= self.zenoh_port <= 65535:
            raise ValueError(f"zenoh_port must lie in 1…65535, got {self.zenoh_port}")
        if not 1 <= self.metaworld_frame_every <= 100:
            raise ValueError(f"metaworld_frame_every must lie in 1…100, got {self.metaworld_frame_every}")
        if self.max_tabs < 0 or self.max_plans_per_minute < 0:
            raise ValueError(
                f"max_tabs and max_plans_per_minute must be ≥ 0 (0: no cap), got {self.max_tabs}, "
                f"{self.max_plans_per_minute}"
            )
        if not 0 < self.max_upload_mib <= 1024:
            raise ValueError(f"max_upload_mib must lie in (0, 1024], got {self.max_upload_mib}")
        if not 1 <= self.camera_every_frames <= 100:
            raise ValueError(f"camera_every_frames must lie in 1…100, got {self.camera_every_frames}")
