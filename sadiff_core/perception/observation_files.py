"""An RGB-D observation of one's own as files: colour image, depth image, camera-and-objects JSON.

The three files (any names):

- **colour**: PNG or JPEG, 8-bit RGB (or grey), any size.
- **depth**: the same size; a 16-bit PNG whose counts times ``depth_scale_m`` are metres
  (millimetres by default; 0 = unknown), or a ``.npy`` float array in metres (0 or NaN =
  unknown). Depth is along the optical axis, registered to the colour image.
- **camera JSON** (``"format": "sadiff-observation"``, ``"version": 1``)::

      {"format": "sadiff-observation", "version": 1,
       "K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],        # at the colour image's resolution
       "T_base_cam": [[...4 rows of 4...]],                # OpenCV camera → robot base, metres
       "depth_scale_m": 0.001,                             # PNG depth only
       "robot": "panda",
       "objects": [
         {"name": "mug", "phrases": ["red mug", "mug"], "box_xyxy_px": [x0, y0, x1, y1]},
         {"name": "cabinet", "phrases": ["cabinet"], "box_xyxy_px": [...]},
         {"name": "drawer", "phrases": ["drawer"], "box_xyxy_px": [...],
          "part_of": "cabinet", "joint": "slide"},
         {"name": "goal", "phrases": ["green target"], "box_xyxy_px": [...], "flat": true}]}

The objects are what the instruction is grounded against: its phrases, most specific first,
and its box in the colour image's pixels. A part of a fixture (a drawer, a door, a lid) names
its fixture in ``part_of`` and its joint (``slide`` or ``hinge``), so the planner knows it opens.
Something lying flat on the table (a goal marker, a mat) is ``"flat": true``: its pixels are
its box's, since none stands above the table.

:func:`load_observation` crops the image to its central square, resamples it to the model's
size (the intrinsics and boxes follow), and masks each object from depth
(:mod:`sadiff_core.perception.depth_mask`), so the rest of the pipeline runs on it as on a simulated
frame. :func:`save_observation` writes the format (the studio's "save observation").
"""

from __future__ import annotations

import io
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from robot.camera import Observation, ObservationError
from sadiff_core.perception.boxes import Box, box_from_mask
from sadiff_core.perception.depth_mask import DepthMaskConfig, segmentation_from_boxes

__all__ = [
    "FORMAT",
    "VERSION",
    "JOINT_KINDS",
    "LabelledObject",
    "LoadedObservation",
    "load_observation",
    "save_observation",
    "square_resample",
    "encode_observation",
    "observation_zip",
    "unzip_observation",
]

FORMAT = "sadiff-observation"
VERSION = 1
JOINT_KINDS = ("slide", "hinge")
MAX_SIDE_PX = 8192
MAX_JSON_BYTES = 1 << 20


@dataclass(frozen=True)
class LabelledObject:
    """An object of a loaded observation, as the detector and planner see it.

    Attributes:
        name: unique key. descriptors: phrases that refer to it, most specific first.
        body: ``name`` (what :func:`~sadiff_core.perception.detect.is_part_of` links).
        part_of: the owning fixture's name for a moving part, else "".
        joint: "slide" / "hinge" for a moving part, else "".
        box_xyxy_px: its box in the loaded (model-size) observation.
    """

    name: str
    descriptors: tuple[str, ...]
    box_xyxy_px: tuple[float, float, float, float]
    part_of: str = ""
    joint: str = ""

    @property
    def body(self) -> str:
        return self.name

    @property
    def phrase(self) -> str:
        return self.descriptors[0]


@dataclass
class LoadedObservation:
    """What :func:`load_observation` returns.

    Attributes:
        observation: at the model's size, with ``seg`` from depth inside the boxes.
        objects: the labelled objects (boxes at the model's size).
        robot: the robot the calibration is for.
        display_rgb: (display, display, 3) uint8 the same square at display size; display_K its intrinsics.
        source: the original (H, W) and the crop (x0, y0, side) in its pixels.
        files: the files it was read from ({"rgb.png" or "rgb.jpg", "depth.png" or
            "depth.npy", "camera.json"} → bytes), to send it on (:meth:`to_zip`).
    """

    observation: Observation
    objects: list[LabelledObject]
    robot: str
    display_rgb: np.ndarray
    display_K: np.ndarray
    source: dict = field(default_factory=dict)
    files: dict[str, bytes] = field(default_factory=dict, repr=False)

    def to_zip(self) -> bytes:
        """The observation as the zip it could have been opened from (:func:`unzip_observation`)."""
        if not self.files:
            raise ObservationError("this observation was not read from files, so it cannot be zipped")
        return observation_zip(self.files)

    def arm_start(self) -> tuple:
        """(robot config, its IK, q0 (n,), gripper opening m, the plan's scene record) a plan on
        this observation starts from: its robot at the ready pose with the gripper open."""
        from robot.ik import arm_ik
        from robot.robots import home_q, robot_config

        robot = robot_config(self.robot)
        return (
            robot,
            arm_ik(robot.name),
            home_q(robot.name),
            robot.finger_open_m,
            {"task": "", "seed": -1, "variant": "", "observation": self.source},
        )


def _read(data: bytes | str | os.PathLike) -> tuple[bytes, str]:
    if isinstance(data, (bytes, bytearray)):
        return bytes(data), ""
    p = Path(data)
    if not p.is_file():
        raise ObservationError(f"no such file: {p}")
    return p.read_bytes(), p.name


def _decode_rgb(data: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise ObservationError("the colour file is not an image OpenCV can read (PNG or JPEG expected)")
    return np.ascontiguousarray(img[:, :, ::-1])


def _decode_depth(data: bytes, name: str, scale_m: float) -> np.ndarray:
    if data[:6] == b"\x93NUMPY" or name.endswith(".npy"):
        try:
            arr = np.load(io.BytesIO(data), allow_pickle=False)
        except ValueError as e:
            raise ObservationError(f"the depth .npy could not be read: {e}") from None
        if arr.ndim != 2 or not np.issubdtype(arr.dtype, np.floating):
            raise ObservationError(f"a .npy depth must be a 2D float array in metres, got {arr.shape} {arr.dtype}")
        return arr.astype(np.float32)
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_ANYDEPTH | cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise ObservationError("the depth file is neither a 16-bit PNG nor a .npy array")
    if img.dtype != np.uint16:
        raise ObservationError(
            f"a depth PNG must be 16-bit (counts × depth_scale_m = metres), got {img.dtype}; "
            "an 8-bit image cannot hold metric depth"
        )
    return img.astype(np.float32) * np.float32(scale_m)


def _matrix(d: dict, key: str, shape: tuple[int, int]) -> np.ndarray:
    if key not in d:
        raise ObservationError(f"the camera JSON lacks {key!r} (a {shape[0]}×{shape[1]} matrix)")
    try:
        m = np.asarray(d[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise ObservationError(f"{key!r} must be a {shape[0]}×{shape[1]} matrix of numbers") from None
    if m.shape != shape or not np.all(np.isfinite(m)):
        raise ObservationError(f"{key!r} must be a finite {shape[0]}×{shape[1]} matrix, got shape {m.shape}")
    return m


def _check_calibration(K: np.ndarray, T: np.ndarray) -> None:
    if K[0, 0] <= 0 or K[1, 1] <= 0 or K[2, 2] != 1 or K[2, 0] or K[2, 1] or K[1, 0]:
        raise ObservationError("K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0 (pixels)")
    R = T[:3, :3]
    if not np.allclose(T[3], [0, 0, 0, 1]) or not np.allclose(R.T @ R, np.eye(3), atol=1e-3) or np.linalg.det(R) < 0:
        raise ObservationError(
            "T_base_cam must be a rigid transform: a rotation (orthonormal, det +1) and a "
            "translation in metres, last row [0, 0, 0, 1]"
        )


def _objects(d: dict, size: tuple[int, int]) -> list[dict]:
    objs = d.get("objects")
    if not isinstance(objs, list) or not objs:
        raise ObservationError("the camera JSON needs 'objects': a list of {name, phrases, box_xyxy_px}")
    w, h = size
    seen: set[str] = set()
    out = []
    for i, o in enumerate(objs):
        where = f"objects[{i}]"
        if not isinstance(o, dict):
            raise ObservationError(f"{where} must be an object with name, phrases and box_xyxy_px")
        name = o.get("name")
        if not isinstance(name, str) or not name.strip():
            raise ObservationError(f"{where}.name must be a non-empty string")
        if name in seen:
            raise ObservationError(f"object name {name!r} appears twice; names must be unique")
        seen.add(name)
        phrases = o.get("phrases", [name])
        if not isinstance(phrases, list) or not phrases or not all(isinstance(p, str) and p.strip() for p in phrases):
            raise ObservationError(f'{where}.phrases must be a non-empty list of phrases ("red mug", "mug")')
        box = o.get("box_xyxy_px")
        try:
            x0, y0, x1, y1 = (float(v) for v in box)
        except (TypeError, ValueError):
            raise ObservationError(f"{where}.box_xyxy_px must be four numbers [x0, y0, x1, y1] (pixels)") from None
        if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
            raise ObservationError(f"{where}.box_xyxy_px {box} must satisfy 0 ≤ x0 < x1 ≤ {w}, 0 ≤ y0 < y1 ≤ {h}")
        flat = o.get("flat", False)
        if not isinstance(flat, bool):
            raise ObservationError(
                f"{where}.flat must be true or false (true: it lies flat on the table), got {flat!r}"
            )
        joint = o.get("joint", "")
        if joint not in ("", *JOINT_KINDS):
            raise ObservationError(f"{where}.joint must be one of {', '.join(JOINT_KINDS)} (or absent), got {joint!r}")
        out.append(
            {
                "name": name,
                "phrases": tuple(p.strip().lower() for p in phrases),
                "box": (x0, y0, x1, y1),
                "part_of": str(o.get("part_of", "")),
                "joint": joint,
                "flat": flat,
            }
        )
    for o in out:
        if o["part_of"] and o["part_of"] not in seen:
            raise ObservationError(f"object {o['name']!r} is part_of {o['part_of']!r}, which is not among the objects")
        if bool(o["part_of"]) != bool(o["joint"]):
            raise ObservationError(f"object {o['name']!r}: a moving part needs both part_of and joint")
    return out


def square_resample(
    image: np.ndarray, K: np.ndarray, side_px: int, nearest: bool = False
) -> tuple[np.ndarray, np.ndarray, tuple[int, int, int]]:
    """Crop ``image`` to its central square and resize it to ``side_px`` (``nearest``: pixel-centre
    aligned nearest sampling, for depth, where averaging would invent points between surfaces).

    Returns:
        image: (side, side, …); K: (3, 3) intrinsics of the result; crop: (x0, y0, side) in the source.
    """
    h, w = image.shape[:2]
    s = min(h, w)
    x0, y0 = (w - s) // 2, (h - s) // 2
    crop = image[y0 : y0 + s, x0 : x0 + s]
    interp = cv2.INTER_NEAREST_EXACT if nearest else (cv2.INTER_AREA if side_px < s else cv2.INTER_LINEAR)
    out = cv2.resize(crop, (side_px, side_px), interpolation=interp)
    k = side_px / s
    K2 = K.copy()
    K2[0, :] *= k
    K2[1, :] *= k
    K2[0, 2] = (K[0, 2] - x0) * k
    K2[1, 2] = (K[1, 2] - y0) * k
    return out, K2, (x0, y0, s)


def load_observation(
    rgb: bytes | str | os.PathLike,
    depth: bytes | str | os.PathLike,
    camera: bytes | str | os.PathLike | dict,
    *,
    model_px: int = 128,
    display_px: int = 256,
    mask: DepthMaskConfig | None = None,
) -> LoadedObservation:
    """Read the three files (paths or their bytes; ``camera`` may be the parsed JSON).

    Raises:
        ObservationError: what is wrong with which file, and what is accepted.
    """
    if isinstance(camera, dict):
        meta = camera
        raw = json.dumps(camera).encode()
    else:
        raw, _ = _read(camera)
        if len(raw) > MAX_JSON_BYTES:
            raise ObservationError(f"the camera JSON is {len(raw)} bytes; at most {MAX_JSON_BYTES} are accepted")
        try:
            meta = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ObservationError(f"the camera file is not JSON: {e}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ObservationError(f'the camera JSON must have "format": "{FORMAT}" (see the format in the docs)')
    if meta.get("version") != VERSION:
        raise ObservationError(
            f"observation version {meta.get('version')!r} is not supported; this build reads {VERSION}"
        )
    K = _matrix(meta, "K", (3, 3))
    T = _matrix(meta, "T_base_cam", (4, 4))
    _check_calibration(K, T)
    scale = meta.get("depth_scale_m", 0.001)
    if not isinstance(scale, (int, float)) or not 0 < scale < 1:
        raise ObservationError(f"depth_scale_m must be metres per count in (0, 1), got {scale!r}")
    robot = meta.get("robot", "panda")
    from robot.robots import ROBOTS

    if robot not in ROBOTS:
        raise ObservationError(f"unknown robot {robot!r}; accepted: {', '.join(ROBOTS)}")

    rgb_raw = _read(rgb)[0]
    rgb_img = _decode_rgb(rgb_raw)
    d_raw, d_name = _read(depth)
    depth_img = _decode_depth(d_raw, d_name, float(scale))
    h, w = rgb_img.shape[:2]
    if max(h, w) > MAX_SIDE_PX or min(h, w) < 32:
        raise ObservationError(f"the colour image is {w}×{h}; sides of 32…{MAX_SIDE_PX} px are accepted")
    if depth_img.shape != (h, w):
        raise ObservationError(
            f"the depth image is {depth_img.shape[1]}×{depth_img.shape[0]} but the colour image "
            f"is {w}×{h}: they must be registered at one resolution"
        )
    depth_img = np.where(np.isfinite(depth_img) & (depth_img > 0), depth_img, 0).astype(np.float32)
    if not depth_img.any():
        raise ObservationError("the depth image has no valid pixel (all zero or NaN)")
    objs = _objects(meta, (w, h))

    rgb_m, K_m, (x0, y0, s) = square_resample(rgb_img, K, model_px)
    depth_m, _, _ = square_resample(depth_img, K, model_px, nearest=True)
    disp, K_d, _ = square_resample(rgb_img, K, display_px)
    k = model_px / s
    boxes, labelled = [], []
    for o in objs:
        bx0, by0, bx1, by1 = o["box"]
        xyxy = (
            max(0.0, (bx0 - x0) * k),
            max(0.0, (by0 - y0) * k),
            min(float(model_px), (bx1 - x0) * k),
            min(float(model_px), (by1 - y0) * k),
        )
        if xyxy[2] - xyxy[0] < 1 or xyxy[3] - xyxy[1] < 1:
            raise ObservationError(
                f"object {o['name']!r} lies outside the image's central square (the model "
                f"sees a {s}×{s} crop at x {x0}…{x0 + s}, y {y0}…{y0 + s}); move or crop the image"
            )
        boxes.append(Box(o["name"], xyxy))
        labelled.append(LabelledObject(o["name"], o["phrases"], xyxy, o["part_of"], o["joint"]))
    flat = {o["name"] for o in objs if o["flat"]}
    obs = segmentation_from_boxes(Observation(rgb_m, depth_m, K_m, T), boxes, mask, flat=flat)
    for lo in labelled:
        if box_from_mask(obs.mask(lo.name)) is None:
            raise ObservationError(
                f"object {lo.name!r}: no pixel of its box "
                + ("has valid depth" if lo.name in flat else "stands above the table in the depth image")
                + "; check its box and the depth scale"
                + ("" if lo.name in flat else ' (an object lying flat on the table: "flat": true)')
            )
    files = {
        "rgb.png" if rgb_raw[:4] == b"\x89PNG" else "rgb.jpg": rgb_raw,
        "depth.npy" if d_raw[:6] == b"\x93NUMPY" or d_name.endswith(".npy") else "depth.png": d_raw,
        "camera.json": raw,
    }
    return LoadedObservation(obs, labelled, robot, disp, K_d, {"size": [w, h], "crop": [x0, y0, s]}, files)


def encode_observation(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    K: np.ndarray,
    T_base_cam: np.ndarray,
    objects: list[dict],
    robot: str = "panda",
    depth_scale_m: float = 0.001,
) -> dict[str, bytes]:
    """The three files' bytes: {"rgb.png", "depth.png" (16-bit, ``depth_scale_m`` per count), "camera.json"}.

    Args:
        objects: [{name, phrases, box_xyxy_px, (part_of, joint)}] in ``rgb``'s pixels.
    """
    counts = np.where(np.isfinite(depth_m) & (depth_m > 0), np.round(depth_m / depth_scale_m), 0)
    if counts.max() > 65535:
        raise ObservationError(
            f"depth up to {float(np.nanmax(depth_m)):.2f} m does not fit 16 bits at {depth_scale_m} m per count"
        )
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "K": np.asarray(K).tolist(),
        "T_base_cam": np.asarray(T_base_cam).tolist(),
        "depth_scale_m": depth_scale_m,
        "robot": robot,
        "objects": objects,
    }
    ok_rgb, png_rgb = cv2.imencode(".png", np.ascontiguousarray(rgb[:, :, ::-1]))
    ok_d, png_d = cv2.imencode(".png", counts.astype(np.uint16))
    if not (ok_rgb and ok_d):
        raise ObservationError("could not encode the images as PNG")
    return {
        "rgb.png": png_rgb.tobytes(),
        "depth.png": png_d.tobytes(),
        "camera.json": json.dumps(meta, indent=1).encode(),
    }


def save_observation(directory: str | os.PathLike, files: dict[str, bytes]) -> dict[str, Path]:
    """Write :func:`encode_observation`'s files into ``directory``; returns {"rgb", "depth", "camera"} → path.

    Each file is written beside its final name and renamed, so a failure leaves no half-written set.
    """
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    tmp = {name: out / f".{name}.tmp" for name in files}
    for name, data in files.items():
        tmp[name].write_bytes(data)
    for name in files:
        os.replace(tmp[name], out / name)
    return {"rgb": out / "rgb.png", "depth": out / "depth.png", "camera": out / "camera.json"}


def observation_zip(files: dict[str, bytes]) -> bytes:
    """:func:`encode_observation`'s files in one zip (what the studio downloads)."""
    import zipfile

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in files.items():
            z.writestr(name, data)
    return buf.getvalue()


def unzip_observation(data: bytes) -> tuple[bytes, bytes, bytes]:
    """(rgb, depth, camera) bytes from a zip holding ``camera.json``, a colour image (``rgb.*``
    or ``color.*``/``colour.*``) and a depth image (``depth.png`` / ``depth.npy``).

    Raises:
        ObservationError: not a zip, too large, or a file missing.
    """
    import zipfile

    try:
        z = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile:
        raise ObservationError("the file is not a zip of rgb.png, depth.png and camera.json") from None
    names = {Path(n).name.lower(): n for n in z.namelist() if not n.endswith("/")}
    if sum(i.file_size for i in z.infolist()) > 4 * MAX_SIDE_PX * MAX_SIDE_PX:
        raise ObservationError("the zip unpacks to more than an observation can hold")

    def pick(what: str, stems: tuple[str, ...], exts: tuple[str, ...]) -> bytes:
        for stem in stems:
            for ext in exts:
                if stem + ext in names:
                    return z.read(names[stem + ext])
        raise ObservationError(
            f"the zip has no {what} ({' / '.join(s + exts[0] for s in stems)}); "
            f"it holds {', '.join(sorted(names)) or 'nothing'}"
        )

    return (
        pick("colour image", ("rgb", "color", "colour"), (".png", ".jpg", ".jpeg")),
        pick("depth image", ("depth",), (".png", ".npy")),
        pick("camera JSON", ("camera",), (".json",)),
    )
