"""The Meta-World side: one environment, its camera frames and its scripted experts, served
over a pipe to :class:`scenes.metaworld.client.MetaWorldEnv`.

Runs in ``.venv-mw`` (``metaworld==3.1.1`` on its pinned MuJoCo 3.3.0) as
``python -m scenes.metaworld.worker``. Requests and replies are pickled dicts, one after the
other on stdin and stdout (pickle frames itself); anything the libraries print goes to stderr.

Requests (``op``):

| op | arguments | reply |
|---|---|---|
| ``reset`` | task, seed, camera[, width_px, height_px] | the first :func:`frame` and ``{"steps": 0}`` |
| ``step`` | action (4,), want_frame | ``{success, steps, reward, truncated, hand_world_m[, frame]}`` |
| ``frame`` | | :func:`frame` of the current state |
| ``rgb`` | width_px, height_px | ``{"rgb": (H, W, 3) uint8}``: the camera's colour image alone, at any size (a playback's) |
| ``expert`` | max_steps, frame_every, frame_steps | the expert run on from here: {success, steps, frames, tracks} |
| ``close`` | | ``{}``, and the worker exits |

A frame (:func:`frame`), images rotated a half turn (the corner cameras' up is the scene's
down; a half turn keeps the camera a rigid one, where a mirror flip would not):
``rgb`` (H, W, 3) uint8; ``depth_m`` (H, W) float32, metres along the optical axis (0 where no
surface is seen: the renderer's far plane); ``seg``
(H, W) int16 into ``object_names`` (the body each pixel's geom belongs to; −1 none);
``K`` (3, 3) pinhole intrinsics (pixel centres at integer + 0.5); ``T_world_cam`` (4, 4) the
camera in Meta-World's world frame, OpenCV axes (x right, y down, z forward); ``hand_world_m``
(3,) the end effector; ``body_world_m`` {name: (3,)} every body's position.

A request that cannot be served is answered ``{"error": message}`` and the worker goes on.
"""

from __future__ import annotations

import os
import pickle
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from scenes.metaworld.protocol import FRAME_HEIGHT_PX, FRAME_WIDTH_PX, MAX_STEPS, env_name, policy_name  # noqa: E402


class Worker:
    """One Meta-World episode at a time, and its renderer."""

    def __init__(self) -> None:
        self.env = None
        self.task = ""
        self.camera = ""
        self.renderer = None
        self.view_renderers: dict[tuple[int, int], object] = {}  # (width, height) → renderer of rgb()
        self.obs = None
        self.steps = 0
        self.success = False
        self.size = (FRAME_WIDTH_PX, FRAME_HEIGHT_PX)

    # ------------------------------------------------------------ requests
    def reset(
        self, task: str, seed: int, camera: str, width_px: int = FRAME_WIDTH_PX, height_px: int = FRAME_HEIGHT_PX
    ) -> dict:
        from metaworld.env_dict import ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE

        self.close_env()
        env = ALL_V3_ENVIRONMENTS_GOAL_OBSERVABLE[env_name(task)](seed=int(seed))
        cams = [env.model.camera(i).name for i in range(env.model.ncam)]
        if camera not in cams:
            raise ValueError(f"unknown camera {camera!r}; the scene's: {', '.join(cams)}")
        size = _check_size(width_px, height_px)
        self.obs, _ = env.reset()
        self.env, self.task, self.camera = env, task, camera
        self.size = size
        self.renderer = _renderer(env.model, size)
        self.steps, self.success = 0, False
        return {"frame": self.frame(), "steps": 0}

    def step(self, action, want_frame: bool = False) -> dict:
        env = self._env()
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (4,) or not np.all(np.isfinite(a)):
            raise ValueError(f"an action is 4 finite numbers (hand dx, dy, dz, grip), got {a.tolist()}")
        self.obs, reward, _, truncated, info = env.step(np.clip(a, -1.0, 1.0))
        self.steps += 1
        self.success = self.success or bool(info["success"])
        out = {
            "success": self.success,
            "steps": self.steps,
            "reward": float(reward),
            "truncated": bool(truncated),
            "hand_world_m": np.asarray(self.obs[:3], float).copy(),
        }
        if want_frame:
            out["frame"] = self.frame()
        return out

    def expert(self, max_steps: int = MAX_STEPS, frame_every: int = 0, frame_steps=None) -> dict:
        """Run the scripted expert on from the current state until success or ``max_steps``
        steps in all. With ``frame_every`` > 0, a frame every that many steps (and the last);
        with ``frame_steps``, a frame at those step counts (0 = now) instead. With either, every
        body's pose at every step (``tracks``: {name: (n, 4, 4)} T_world_body)."""
        import metaworld.policies as policies

        self._env()  # an episode must be running
        policy = getattr(policies, policy_name(self.task))()
        wanted = set(int(k) for k in frame_steps) if frame_steps is not None else None
        record = bool(frame_every) or wanted is not None

        def due() -> bool:
            return self.steps in wanted if wanted is not None else self.steps % frame_every == 0

        frames, tracks = [], {n: [] for n in self._body_names()}
        if record:
            self._track(tracks)
            if due():
                frames.append(self.frame())
        while self.steps < max_steps and not self.success:
            self.step(policy.get_action(self.obs))
            if record:
                self._track(tracks)
                if due():
                    frames.append(self.frame())
        if frame_every and wanted is None and (not frames or frames[-1]["steps"] != self.steps):
            frames.append(self.frame())
        return {
            "success": self.success,
            "steps": self.steps,
            "frames": frames,
            "tracks": {n: np.asarray(v, np.float32) for n, v in tracks.items()} if record else {},
        }

    def rgb(self, width_px: int, height_px: int) -> dict:
        """The camera's colour image alone at ``width_px`` × ``height_px`` (rotated as :meth:`frame`'s)."""
        env = self._env()
        size = _check_size(width_px, height_px)
        r = self.view_renderers.get(size)
        if r is None:
            r = self.view_renderers[size] = _renderer(env.model, size)
        r.update_scene(env.data, camera=self.camera)
        return {"rgb": np.ascontiguousarray(r.render()[::-1, ::-1])}

    def frame(self) -> dict:
        import mujoco

        env, r = self._env(), self.renderer
        m, d = env.model, env.data
        r.update_scene(d, camera=self.camera)
        rgb = r.render()
        r.enable_depth_rendering()
        r.update_scene(d, camera=self.camera)
        depth = r.render()
        r.disable_depth_rendering()
        r.enable_segmentation_rendering()
        r.update_scene(d, camera=self.camera)
        seg = r.render()
        r.disable_segmentation_rendering()
        geom_ids = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
        body_of_geom = np.r_[m.geom_bodyid, -1]  # index −1 → −1
        bodies = np.where(geom_ids >= 0, body_of_geom[geom_ids], -1)
        visible = sorted({int(b) for b in np.unique(bodies) if b > 0})  # 0 is the world: the floor
        names = [m.body(b).name or f"body{b}" for b in visible]
        lut = np.full(m.nbody + 1, -1, np.int16)
        lut[visible] = np.arange(len(visible), dtype=np.int16)
        seg_idx = lut[bodies]
        depth = np.where(geom_ids >= 0, depth, 0.0)  # no surface there (the sky): no depth, as a real camera
        cam = m.camera(self.camera).id
        fovy = float(m.cam_fovy[cam])
        w, h = self.size
        f_px = 0.5 * h / np.tan(np.deg2rad(fovy) / 2.0)
        K = np.array([[f_px, 0.0, w / 2.0], [0.0, f_px, h / 2.0], [0.0, 0.0, 1.0]])
        T = np.eye(4)
        # MuJoCo's camera: x right, y up, looking along −z; OpenCV's: y down, z forward; the
        # half turn about the optical axis then negates x and y: together diag(−1, 1, −1).
        T[:3, :3] = d.cam_xmat[cam].reshape(3, 3) @ np.diag([-1.0, 1.0, -1.0])
        T[:3, 3] = d.cam_xpos[cam]
        return {
            "rgb": np.ascontiguousarray(rgb[::-1, ::-1]),
            "depth_m": np.ascontiguousarray(depth[::-1, ::-1], dtype=np.float32),
            "seg": np.ascontiguousarray(seg_idx[::-1, ::-1]),
            "object_names": names,
            "K": K,
            "T_world_cam": T,
            "hand_world_m": np.asarray(self.obs[:3], float).copy(),
            "body_world_m": {n: d.xpos[m.body(n).id].copy() for n in self._body_names()},
            "steps": self.steps,
            "success": self.success,
        }

    # ------------------------------------------------------------ internals
    def _env(self):
        if self.env is None:
            raise RuntimeError("no episode: send a reset first")
        return self.env

    def _body_names(self) -> list[str]:
        m = self._env().model
        return [m.body(i).name for i in range(1, m.nbody) if m.body(i).name]

    def _track(self, tracks: dict) -> None:
        m, d = self.env.model, self.env.data
        for n in tracks:
            b = m.body(n).id
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = d.xmat[b].reshape(3, 3), d.xpos[b]
            tracks[n].append(T)

    def close_env(self) -> None:
        for r in [self.renderer, *self.view_renderers.values()]:
            if r is not None:
                r.close()
        self.view_renderers = {}
        if self.env is not None:
            self.env.close()
        self.env = self.renderer = None


def _check_size(width_px, height_px) -> tuple[int, int]:
    """(width, height) of an image the worker renders.

    Raises:
        ValueError: outside 16…1280 × 16…960 pixels.
    """
    if not (16 <= int(width_px) <= 1280 and 16 <= int(height_px) <= 960):
        raise ValueError(f"image size must lie in 16…1280 × 16…960 pixels, got {width_px} × {height_px}")
    return int(width_px), int(height_px)


def _renderer(model, size: tuple[int, int]):
    """An offscreen MuJoCo renderer of ``size`` (width, height), the model's framebuffer grown to fit."""
    import mujoco

    model.vis.global_.offwidth = max(model.vis.global_.offwidth, size[0])
    model.vis.global_.offheight = max(model.vis.global_.offheight, size[1])
    return mujoco.Renderer(model, size[1], size[0])


def serve(inp, out) -> None:
    """Answer pickled requests from ``inp`` on ``out`` until ``close`` or the end of ``inp``."""
    worker = Worker()
    ops = {
        "reset": worker.reset,
        "step": worker.step,
        "frame": worker.frame,
        "rgb": worker.rgb,
        "expert": worker.expert,
    }
    while True:
        try:
            req = pickle.load(inp)
        except EOFError:
            break
        op = req.pop("op", None)
        if op == "close":
            pickle.dump({}, out)
            out.flush()
            break
        try:
            if op not in ops:
                raise ValueError(f"unknown request {op!r}; accepted: {', '.join([*ops, 'close'])}")
            reply = ops[op](**req)
        except Exception as e:  # the client raises it; the worker serves the next request
            reply = {"error": f"{type(e).__name__}: {e}"}
        pickle.dump(reply, out, protocol=pickle.HIGHEST_PROTOCOL)
        out.flush()
    worker.close_env()


def main() -> None:
    out = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # what the libraries print must not reach the pipe
    sys.stdout = sys.stderr
    serve(sys.stdin.buffer, out)


if __name__ == "__main__":
    main()
