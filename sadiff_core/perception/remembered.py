"""A reference the new frame does not show, remembered from an earlier frame of the scene.

A book pushed onto a flat goal marker hides it, and a closed loop's re-plan on the frame the
push left must still know where the marker is. Nothing a plan does moves its reference (it is
what the target moves to or onto), so where the reference was last seen is where it is: its
box and its depth points come from the earlier frame. The target is never remembered: it is
what moved.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Sequence

import numpy as np

from robot.camera import Observation
from sadiff_core.perception.boxes import Box, boxes_from_segmentation
from sadiff_core.perception.detect import DescribedObject, DetectionError, detection_points_base

__all__ = ["detect_remembering", "name_boxes_remembering", "reference_points"]


def detect_remembering(
    detector,
    observation: Observation,
    earlier: Observation | None,
    instruction: str,
    objects: Sequence[DescribedObject],
) -> list[Box]:
    """``detector.detect`` on ``observation``; where a reference is not seen in it, the
    detection on ``earlier`` with the boxes of what is seen now.

    Raises:
        DetectionError: the new frame's, where ``earlier`` is None, does not ground either, or
            a named object other than the reference is not seen now.
    """
    try:
        return detector.detect(observation, instruction, objects)
    except DetectionError as hidden:
        if earlier is None:
            raise
        try:
            then = detector.detect(earlier, instruction, objects)
        except DetectionError:
            raise hidden from None
        now = boxes_from_segmentation(observation, [b.name for b in then if b.name in observation.object_names])
        boxes = []
        for b in then:
            if b.name in now:
                boxes.append(replace(b, xyxy_px=now[b.name].xyxy_px))
            elif b.role == "reference":
                boxes.append(b)
            else:
                raise hidden from None
        return boxes


def name_boxes_remembering(observation: Observation, earlier: Observation | None, names: Sequence[str]) -> list[Box]:
    """Boxes of ``names`` (the target first, then the reference; each box's phrase its name)
    from ``observation``'s segmentation, a reference hidden now boxed from ``earlier``.

    Raises:
        DetectionError: the target, or a reference seen in neither frame, is not visible.
    """
    found = boxes_from_segmentation(observation, [n for n in names if n in observation.object_names])
    if earlier is not None:
        then = boxes_from_segmentation(earlier, [n for n in names[1:] if n in earlier.object_names])
        found = {**then, **found}
    missing = [n for n in names if n not in found]
    if missing:
        raise DetectionError(f"the {missing[0]} is not visible in the camera image at this step", [])
    return [Box(n, found[n].xyxy_px, n) for n in names]


def reference_points(
    observation: Observation, earlier: Observation | None, reference: Box, min_points: int = 8
) -> np.ndarray:
    """(n, 3) the reference's depth points, base frame: from ``observation``, or from
    ``earlier`` where fewer than ``min_points`` of its pixels are seen now (hidden under the
    target; the box of a hidden reference holds the target's points now)."""
    seen = (
        observation.seg is not None
        and reference.name in observation.object_names
        and int(observation.mask(reference.name).sum()) >= min_points
    )
    if seen or earlier is None:
        return detection_points_base(observation, reference)
    return detection_points_base(earlier, reference)
