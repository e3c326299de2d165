"""What a tab's instruction names in its scene: the instruction, and each object it names found in
the camera image with the 3D extent a robot would measure from depth.

Detections are drawn on the camera image and as boxes in the 3D view; planning, a compound
instruction's steps and an opened plan replace them with the boxes they used, so the operator
always sees what the shown plan was grounded on.
"""

from __future__ import annotations

import threading
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from app.config import StudioConfig
from app.scene_source import SceneSource
from robot.camera import Observation
from sadiff_core.perception.boxes import Box
from sadiff_core.perception.detect import DetectionError, Detector, detection_points_base

__all__ = ["Detection", "Perception"]


@dataclass(frozen=True)
class Detection:
    """One detected object with its 3D extent, as a robot would measure it.

    Attributes:
        box: the detector's box, pixels of the model-resolution observation.
        label: how the scene names the object ("red block").
        points_base: (N, 3) observed depth points inside the box and on the object's mask,
            base frame, metres.
        lo_m, hi_m: (3,) corners of the axis-aligned box around ``points_base`` (trimmed),
            base frame, metres; None when no depth point was observed.
    """

    box: Box
    label: str
    points_base: np.ndarray
    lo_m: np.ndarray | None
    hi_m: np.ndarray | None

    @property
    def centre_m(self) -> np.ndarray | None:
        return None if self.lo_m is None else (self.lo_m + self.hi_m) / 2.0


class Perception:
    """The tab's last instruction and its detections.

    Attributes (guarded by the perception's lock, held only while they are read or written,
    never while the detector runs):
        instruction: the last instruction detected, planned or opened ("" for none).
        detections: what it names, in the observation the shown plan was made on.

    Args:
        config: studio settings (the 3D box's trim).
        source: the scene detected in.
        detector: finds the boxes an instruction names.
    """

    def __init__(self, config: StudioConfig, source: SceneSource, detector: Detector) -> None:
        self.config = config
        self.source = source
        self.detector = detector
        self._lock = threading.Lock()
        self.instruction: str = ""
        self.detections: list[Detection] = []

    def reset(self, instruction: str = "") -> None:
        """A new scene: its own instruction (an episode's) and nothing detected yet."""
        with self._lock:
            self.instruction, self.detections = instruction, []

    def set_instruction(self, instruction: str) -> None:
        with self._lock:
            self.instruction = instruction

    def detect(self, instruction: str) -> list[Detection]:
        """Detect the objects ``instruction`` refers to in the current observation.

        Raises:
            DetectionError: no scene, or nothing the instruction names is in view (the
                detections are cleared then).
        """
        self.source.require("detect")
        self.set_instruction(instruction)
        try:
            boxes = self.detector.detect(self.source.observation, instruction, self.source.objects)
        except DetectionError:
            self.clear()
            raise
        return self.show(boxes)

    def detect_named(self, names: list[str]) -> list[Detection]:
        """Detections of the named objects (a decomposition's), boxed from the segmentation: a
        compound instruction names its objects by step, which the detector cannot ground at once."""
        from sadiff_core.perception.boxes import boxes_from_segmentation

        self.source.require("detect")
        obs = self.source.observation
        boxes = boxes_from_segmentation(obs, [n for n in dict.fromkeys(names) if n in obs.object_names])
        return self.show(boxes.values())

    def show(self, boxes: Iterable[Box], observation: Observation | None = None) -> list[Detection]:
        """Make ``boxes`` (in ``observation``, default the scene's) the detections; returns a copy."""
        dets = [self.measure(b, observation) for b in boxes]
        with self._lock:
            self.detections = dets
        return list(dets)

    def clear(self) -> None:
        with self._lock:
            self.detections = []

    def measure(self, box: Box, observation: Observation | None = None) -> Detection:
        """``box`` with its label and the 3D extent of its depth points in ``observation``
        (default: the scene's), the extremes trimmed (edge pixels mix object and background)."""
        obs = observation if observation is not None else self.source.observation
        assert obs is not None
        obj = next((o for o in self.source.objects if o.name == box.name), None)
        label = obj.phrase if obj is not None else box.name
        pts = detection_points_base(obs, box)
        if len(pts) == 0:
            return Detection(box, label, pts, None, None)
        q = self.config.box_trim_frac
        lo, hi = np.quantile(pts, [q, 1.0 - q], axis=0) if len(pts) >= 10 else (pts.min(0), pts.max(0))
        return Detection(box, label, pts, np.asarray(lo), np.asarray(hi))

    def describe(self) -> dict:
        """Plain data: the instruction and every detection's box, label, point count and centre."""
        with self._lock:
            instruction, dets = self.instruction, list(self.detections)
        return {
            "instruction": instruction,
            "detections": [
                {**d.box.to_dict(), "label": d.label, "n_points": int(len(d.points_base)),
                 "centre_m": None if d.centre_m is None else [round(float(v), 4) for v in d.centre_m]}
                for d in dets
            ],
        }  # fmt: skip
