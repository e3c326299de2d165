"""The demonstration dataset on disk: a zarr (v3) group anyone can open with plain ``zarr``.

Laid out like Diffusion Policy and Im2Flow2Act (``data/<key>``, ``meta/<key>``), but since
every demo has the same T and N, each array is preallocated with the demo index as its
first axis and one demo per chunk (chunks grouped into shard files of ``demos_per_shard``
demos, so 2,400 demos are not 70,000 small files). Only one process writes (the generator's
parent; workers only compute demos); zarr's local store replaces a file atomically (temp
file + rename), and ``meta/done[i]`` is set after all of demo ``i``'s arrays are written,
so an interrupted run leaves no half-written demo behind: its done flag is still False and
the rerun redoes it.
The schema (every key, shape, dtype, unit and frame) is in ``docs/dataset.md``.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import zarr

from sadiff_core.data.demo import Demo

__all__ = ["SCHEMA_VERSION", "FORMAT", "StoreShape", "DemoStore", "DemoDataset", "StoreError", "dir_size_bytes"]

SCHEMA_VERSION = 1
FORMAT = "sadiff-demos"


class StoreError(RuntimeError):
    """A store that does not exist, does not match the request, or cannot take a demo."""


@dataclass(frozen=True)
class StoreShape:
    """The fixed sizes every array of a store is preallocated with.

    Attributes:
        n_demos: number of demo slots.
        n_frames: T. n_points: N. width_px, height_px: image size.
        max_objects: slots for task (non-distractor) objects per demo.
        max_distractors: slots for distractors per demo.
        max_arm_joints: slots for arm joints (7 for the Panda; the UR10's 6 leave a NaN).
        demos_per_shard: demos stored together in one file (a zarr v3 shard; each demo is still
            its own chunk inside it). 1 stores every chunk as its own file: ~30 files per demo,
            which on a 4 kB-block file system takes ~4× the disk space of 32-demo shards.
    """

    n_demos: int
    n_frames: int = 32
    n_points: int = 256
    width_px: int = 128
    height_px: int = 128
    max_objects: int = 4
    max_distractors: int = 4
    max_arm_joints: int = 7
    demos_per_shard: int = 32

    def __post_init__(self) -> None:
        for k, v in asdict(self).items():
            if not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"StoreShape.{k} must be a positive integer, got {v!r}")


def _arrays(s: StoreShape) -> dict[str, tuple[tuple[int, ...], str, object]]:
    """key → (per-demo shape, dtype, fill value)."""
    T, N, H, W = s.n_frames, s.n_points, s.height_px, s.width_px
    nan = float("nan")
    return {
        "data/flow_px": ((T, N, 2), "float32", nan),
        "data/visible": ((T, N), "bool", False),
        "data/keypoints_px": ((N, 2), "float32", nan),
        "data/rgb0": ((H, W, 3), "uint8", 0),
        "data/depth0_m": ((H, W), "float32", nan),
        "data/seg0": ((H, W), "int16", -1),
        "data/K": ((3, 3), "float64", nan),
        "data/T_base_cam": ((4, 4), "float64", nan),
        "data/target_box_xyxy_px": ((4,), "float32", nan),
        "data/boxes_xyxy_px": ((s.max_objects, 4), "float32", nan),
        "data/distractor_boxes_xyxy_px": ((s.max_distractors, 4), "float32", nan),
        "data/T_base_obj": ((T, 4, 4), "float64", nan),
        "data/T_base_tcp": ((T, 4, 4), "float64", nan),
        "data/q_rad": ((T, s.max_arm_joints), "float32", nan),
        "data/gripper_m": ((T,), "float32", nan),
        "data/t_s": ((T,), "float64", nan),
        "data/tick": ((T,), "int32", -1),
        "meta/done": ((), "bool", False),
        "meta/seed": ((), "int64", -1),
        "meta/n_ticks": ((), "int32", -1),
        "meta/gen_time_s": ((), "float64", nan),
        "meta/task": ((), str, ""),
        "meta/skill": ((), str, ""),
        "meta/variant": ((), str, ""),
        "meta/robot": ((), str, ""),
        "meta/instruction": ((), str, ""),
        "meta/target": ((), str, ""),
        "meta/target_body": ((), str, ""),
        "meta/box_names": ((s.max_objects,), str, ""),
        "meta/distractor_names": ((s.max_distractors,), str, ""),
        "meta/skipped_seeds": ((), str, "[]"),
    }


def dir_size_bytes(path: str | os.PathLike) -> int:
    """Bytes of all files under ``path``."""
    return sum(f.stat().st_size for f in Path(path).rglob("*") if f.is_file())


def _boxes_array(boxes: dict, n_slots: int, what: str, demo: Demo) -> tuple[np.ndarray, list[str]]:
    names = list(boxes)
    if len(names) > n_slots:
        raise StoreError(f"{demo.task} seed {demo.seed} has {len(names)} {what}, the store holds {n_slots}")
    arr = np.full((n_slots, 4), np.nan, dtype=np.float32)
    for j, n in enumerate(names):
        arr[j] = boxes[n].xyxy_px
    return arr, names + [""] * (n_slots - len(names))


class DemoStore:
    """A zarr group of preallocated demo slots.

    Open with :meth:`create` (new, or reopen to resume when the shape and info match) or
    :meth:`open`. Attributes: ``group`` (the zarr group), ``shape`` (:class:`StoreShape`),
    ``info`` (the ``info`` attribute: schema version, T, N, image size, tasks, seeds, …).
    """

    def __init__(self, group: zarr.Group) -> None:
        self.group = group
        info = dict(group.attrs.get("info", {}))
        if info.get("format") != FORMAT:
            raise StoreError(f"{group.store} is not a {FORMAT} store (its attrs lack info.format = {FORMAT!r})")
        if info.get("schema_version") != SCHEMA_VERSION:
            raise StoreError(f"store schema version {info.get('schema_version')} is not the supported {SCHEMA_VERSION}")
        self.info = info
        self.shape = StoreShape(**info["shape"])

    # ------------------------------------------------------------------ opening
    @classmethod
    def create(cls, path: str | os.PathLike, shape: StoreShape, info: dict) -> "DemoStore":
        """Make a store at ``path``, or reopen the one there if it was made with the same shape and info.

        Args:
            info: JSON-able description (tasks, seed plan, config); ``format``, ``schema_version``
                and ``shape`` are added.
        Raises:
            StoreError: a store exists at ``path`` with another shape or info.
        """
        path = Path(path)
        full = {"format": FORMAT, "schema_version": SCHEMA_VERSION, "shape": asdict(shape), **info}
        full = json.loads(json.dumps(full))  # exactly what the attrs will hold
        if (path / "zarr.json").exists():
            store = cls.open(path, mode="r+")
            old = {k: v for k, v in store.info.items() if k in full}
            if old != full:
                diff = sorted(k for k in full if old.get(k) != full[k])
                raise StoreError(
                    f"{path} holds a dataset made with other settings ({', '.join(diff)} differ); "
                    "pick another --out directory or delete it to start over"
                )
            return store
        if path.exists() and any(path.iterdir()):
            raise StoreError(f"{path} exists and is not a zarr store; pick an empty or new directory")
        group = zarr.open_group(str(path), mode="w")
        n = shape.n_demos
        per_shard = min(shape.demos_per_shard, n)
        for key, (per_demo, dtype, fill) in _arrays(shape).items():
            shards = None if per_shard == 1 else (per_shard, *per_demo)
            group.create_array(
                key, shape=(n, *per_demo), chunks=(1, *per_demo), shards=shards, dtype=dtype, fill_value=fill
            )
        group.attrs["info"] = full
        return cls(group)

    @classmethod
    def open(cls, path: str | os.PathLike, mode: str = "r") -> "DemoStore":
        if not (Path(path) / "zarr.json").exists():
            raise StoreError(f"no dataset at {path} (no zarr.json)")
        if mode not in ("r", "r+"):
            raise StoreError(f"mode must be 'r' or 'r+', got {mode!r}")
        return cls(zarr.open_group(str(path), mode=mode))

    # ------------------------------------------------------------------ access
    def __len__(self) -> int:
        return self.shape.n_demos

    def done(self) -> np.ndarray:
        """(n_demos,) bool: slots whose demo is completely written."""
        return np.asarray(self.group["meta/done"][:], dtype=bool)

    def set_info(self, **updates) -> None:
        """Add or replace keys of the ``info`` attribute (only from one process at a time)."""
        info = dict(self.group.attrs["info"])
        info.update(json.loads(json.dumps(updates)))
        self.group.attrs["info"] = info
        self.info = info

    def write(self, i: int, demo: Demo, skipped_seeds: list[int] = ()) -> None:
        """Write ``demo`` into slot ``i``; the done flag is set last.

        Args:
            skipped_seeds: seeds tried for this slot before ``demo.seed`` whose oracle failed.
        Raises:
            StoreError: a slot out of range or a demo whose sizes do not fit the store.
        """
        s, g = self.shape, self.group
        if not 0 <= i < s.n_demos:
            raise StoreError(f"slot {i} out of range 0…{s.n_demos - 1}")
        want = (s.n_frames, s.n_points, 2)
        if demo.flow_px.shape != want or demo.rgb0.shape != (s.height_px, s.width_px, 3):
            raise StoreError(
                f"demo flow {demo.flow_px.shape} / image {demo.rgb0.shape} does not fit the store's "
                f"{want} / {(s.height_px, s.width_px, 3)}"
            )
        n_arm = demo.q_rad.shape[1]
        if n_arm > s.max_arm_joints:
            raise StoreError(f"demo has {n_arm} arm joints, the store holds {s.max_arm_joints}")
        g["meta/done"][i] = False
        boxes, box_names = _boxes_array(demo.boxes, s.max_objects, "task objects", demo)
        dboxes, d_names = _boxes_array(demo.distractor_boxes, s.max_distractors, "distractors", demo)
        # seg0 indexes [box_names…, distractor_names…] so it needs no per-demo object list.
        remap = np.full(len(demo.object_names) + 1, -1, dtype=np.int16)  # last entry: seg −1
        for j, name in enumerate(demo.object_names):
            if name in demo.boxes:
                remap[j] = box_names.index(name)
            elif name in demo.distractor_boxes:
                remap[j] = s.max_objects + d_names.index(name)
        seg0 = remap[np.where(demo.seg0 < 0, len(demo.object_names), demo.seg0)]
        q = np.full((s.n_frames, s.max_arm_joints), np.nan, dtype=np.float32)
        q[:, :n_arm] = demo.q_rad
        values = {
            "data/flow_px": demo.flow_px,
            "data/visible": demo.visible,
            "data/keypoints_px": demo.keypoints_px,
            "data/rgb0": demo.rgb0,
            "data/depth0_m": demo.depth0_m,
            "data/seg0": seg0,
            "data/K": demo.K,
            "data/T_base_cam": demo.T_base_cam,
            "data/target_box_xyxy_px": np.asarray(demo.target_box_xyxy_px, dtype=np.float32),
            "data/boxes_xyxy_px": boxes,
            "data/distractor_boxes_xyxy_px": dboxes,
            "data/T_base_obj": demo.T_base_obj,
            "data/T_base_tcp": demo.T_base_tcp,
            "data/q_rad": q,
            "data/gripper_m": demo.gripper_m,
            "data/t_s": demo.t_s,
            "data/tick": demo.ticks,
            "meta/seed": demo.seed,
            "meta/n_ticks": demo.n_ticks,
            "meta/gen_time_s": demo.gen_time_s,
            "meta/task": demo.task,
            "meta/skill": demo.skill,
            "meta/variant": demo.variant,
            "meta/robot": demo.robot,
            "meta/instruction": demo.instruction,
            "meta/target": demo.target,
            "meta/target_body": demo.target_body,
            "meta/box_names": np.array(box_names, dtype=object),
            "meta/distractor_names": np.array(d_names, dtype=object),
            "meta/skipped_seeds": json.dumps([int(v) for v in skipped_seeds]),
        }
        for key, (_per_demo, dtype, _) in _arrays(s).items():
            if key == "meta/done":
                continue
            v = values[key]
            if dtype is str:
                g[key][i] = v
            else:
                g[key][i] = np.asarray(v).astype(dtype, copy=False)
        g["meta/done"][i] = True

    def read(self, i: int) -> dict:
        """Every array of slot ``i`` as numpy (strings as ``str``, name lists as ``list[str]``)."""
        out = {}
        for key, (per_demo, dtype, _) in _arrays(self.shape).items():
            v = self.group[key][i]
            name = key.split("/", 1)[1]
            if dtype is str:
                v = [str(x) for x in np.asarray(v).reshape(-1)] if per_demo else str(v)
            elif not per_demo:
                v = np.asarray(v).item()
            else:
                v = np.asarray(v)
            out[name] = v
        out["skipped_seeds"] = json.loads(out["skipped_seeds"])
        return out


class DemoDataset:
    """Read-only numpy access to the finished demos of a store (for training).

    Indexing runs over the done demos only, in slot order. ``ds[j]`` is a dict of numpy
    arrays and strings (see :meth:`DemoStore.read`); :meth:`array` loads one key for all.

    Args:
        path: the store directory.
        tasks: keep only these tasks (None keeps all).
    """

    def __init__(self, path: str | os.PathLike, tasks: list[str] | None = None) -> None:
        self.store = DemoStore.open(path, mode="r")
        done = self.store.done()
        if tasks is not None:
            task_of = np.array(self.store.group["meta/task"][:].tolist(), dtype=object)
            unknown = sorted(set(tasks) - set(self.store.info.get("tasks", [])))
            if unknown:
                raise StoreError(f"tasks {unknown} are not in this dataset; it has {self.store.info.get('tasks')}")
            done &= np.isin(task_of, list(tasks))
        self.slots = np.nonzero(done)[0]

    @property
    def info(self) -> dict:
        return self.store.info

    def __len__(self) -> int:
        return len(self.slots)

    def __getitem__(self, j: int) -> dict:
        if not -len(self) <= j < len(self):
            raise IndexError(f"demo {j} out of range for {len(self)} demos")
        return self.store.read(int(self.slots[j]))

    def array(self, key: str) -> np.ndarray:
        """(n_done, …) one key (``"flow_px"``, ``"data/flow_px"``, ``"meta/task"``) for every done demo."""
        if "/" not in key:
            key = f"meta/{key}" if f"meta/{key}" in self.store.group else f"data/{key}"
        if key not in self.store.group:
            raise StoreError(f"no array {key!r} in the dataset")
        arr = self.store.group[key]
        if len(self.slots) == 0:
            return np.asarray(arr[:0])
        lo, hi = int(self.slots[0]), int(self.slots[-1]) + 1
        return np.asarray(arr[lo:hi])[self.slots - lo]
