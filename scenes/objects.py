"""Object builders: primitives, containers and articulated fixtures added to an MjSpec.

Every builder adds one root body named ``name`` (plus, for articulated fixtures, a moving
part ``{name}_part`` with its joint ``{name}_joint``) and returns nothing; the task keeps a
:class:`SceneObject` record with the descriptors the detector grounds instructions against.

MuJoCo collides meshes by their convex hulls, so hollow things (cups, bowls, drawers) are
compounds of boxes: a bottom and walls. Sizes are in metres, masses in kilograms, yaw in
radians about the world z axis.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

__all__ = [
    "SceneObject",
    "COLOURS",
    "yaw_quat",
    "add_box",
    "add_cylinder",
    "add_sphere",
    "add_round_container",
    "add_box_container",
    "add_beads",
    "add_marker",
    "add_drawer_cabinet",
    "add_sliding_door_cabinet",
    "add_sliding_lid_box",
    "add_hinged_door_cabinet",
    "add_hinged_lid_chest",
]

COLOURS: dict[str, tuple[float, float, float, float]] = {
    "red": (0.82, 0.12, 0.12, 1.0),
    "green": (0.15, 0.65, 0.2, 1.0),
    "blue": (0.15, 0.3, 0.85, 1.0),
    "yellow": (0.95, 0.82, 0.1, 1.0),
    "orange": (0.95, 0.5, 0.08, 1.0),
    "purple": (0.5, 0.2, 0.7, 1.0),
    "black": (0.08, 0.08, 0.09, 1.0),
    "white": (0.93, 0.93, 0.9, 1.0),
    "grey": (0.5, 0.5, 0.52, 1.0),
    "brown": (0.45, 0.28, 0.12, 1.0),
    "pink": (0.95, 0.5, 0.7, 1.0),
    "cyan": (0.1, 0.75, 0.8, 1.0),
    "silver": (0.72, 0.74, 0.78, 1.0),
    "teal": (0.0, 0.5, 0.5, 1.0),
    "beige": (0.85, 0.78, 0.6, 1.0),
    "navy": (0.08, 0.12, 0.4, 1.0),
}


@dataclass
class SceneObject:
    """One object of an episode and what it is called.

    Attributes:
        name: unique key in the episode (``"cup"``, ``"distractor_1"``).
        category: what it is (``"cup"``); the noun instructions use.
        colour: colour word (``"black"``).
        body: MuJoCo root body name.
        role: ``"source"``, ``"target"``, ``"goal"``, ``"fixture"`` or ``"distractor"``.
        part: the moving part's body for articulated objects (drawer, door), else ``body``.
        joint: the articulation's joint name, if any.
        synonyms: other nouns that name the category (``"mug"`` for a cup is *not* one).
        size_m: (3,) rough half extents, metres (for placement and grasping).
    """

    name: str
    category: str
    colour: str
    body: str
    role: str
    part: str = ""
    joint: str = ""
    synonyms: tuple[str, ...] = ()
    size_m: tuple[float, float, float] = (0.03, 0.03, 0.03)
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.part:
            self.part = self.body

    @property
    def phrase(self) -> str:
        """How an instruction names it: ``"black cup"``."""
        return f"{self.colour} {self.category}".strip()

    @property
    def descriptors(self) -> tuple[str, ...]:
        """Every phrase that refers to this object, most specific first."""
        nouns = (self.category, *self.synonyms)
        return tuple(f"{self.colour} {n}" for n in nouns) + nouns

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "category": self.category,
            "colour": self.colour,
            "role": self.role,
            "body": self.body,
            "part": self.part,
            "joint": self.joint,
            "descriptors": list(self.descriptors),
        }


def yaw_quat(yaw_rad: float) -> list[float]:
    """MuJoCo (w, x, y, z) quaternion of a rotation by yaw about z."""
    return [float(np.cos(yaw_rad / 2)), 0.0, 0.0, float(np.sin(yaw_rad / 2))]


def _body(spec: mujoco.MjSpec, name: str, pos, yaw: float, free: bool, parent=None):
    parent = spec.worldbody if parent is None else parent
    body = parent.add_body(name=name, pos=list(pos), quat=yaw_quat(yaw))
    if free:
        body.add_freejoint(name=f"{name}_free")
    return body


def _geom(body, name: str, gtype, size, pos=(0, 0, 0), rgba=(0.5, 0.5, 0.5, 1), mass: float | None = None, **kw):
    g = body.add_geom(name=name, type=gtype, size=list(size), pos=list(pos), rgba=list(rgba), **kw)
    g.friction = [1.0, 0.005, 0.0001]
    g.condim = 4
    if mass is not None:
        g.mass = mass
    return g


BOX = mujoco.mjtGeom.mjGEOM_BOX
CYL = mujoco.mjtGeom.mjGEOM_CYLINDER
SPHERE = mujoco.mjtGeom.mjGEOM_SPHERE


def add_box(spec, name, pos, yaw, half_m, rgba, mass=0.1, free=True):
    """A solid box resting on its bottom face at ``pos`` (its centre)."""
    body = _body(spec, name, pos, yaw, free)
    _geom(body, f"{name}_g", BOX, half_m, rgba=rgba, mass=mass)
    return body


def add_cylinder(spec, name, pos, yaw, radius_m, half_height_m, rgba, mass=0.1, free=True):
    """An upright solid cylinder centred at ``pos``."""
    body = _body(spec, name, pos, yaw, free)
    _geom(body, f"{name}_g", CYL, (radius_m, half_height_m, 0), rgba=rgba, mass=mass)
    return body


def add_sphere(spec, name, pos, radius_m, rgba, mass=0.1, free=True):
    body = _body(spec, name, pos, 0.0, free)
    g = _geom(body, f"{name}_g", SPHERE, (radius_m, 0, 0), rgba=rgba, mass=mass)
    g.friction = [1.0, 0.02, 0.002]  # rolling friction keeps a ball from rolling off forever
    g.condim = 6
    return body


def add_round_container(
    spec,
    name,
    pos_bottom,
    yaw,
    radius_m,
    height_m,
    rgba,
    *,
    wall_m=0.004,
    n_walls=14,
    mass=0.12,
    free=True,
    handle: bool = False,
):
    """A cup, bowl, pot or glass: a disc bottom and ``n_walls`` box staves.

    ``pos_bottom`` is the centre of the outside bottom face. With ``handle`` a mug handle is
    added on the local −y side (grasps approach from +y or the front, never the handle).
    """
    body = _body(spec, name, pos_bottom, yaw, free)
    m_wall = mass * 0.75 / n_walls
    _geom(body, f"{name}_bottom", CYL, (radius_m, wall_m / 2, 0), pos=(0, 0, wall_m / 2), rgba=rgba, mass=mass * 0.25)
    chord = 2 * radius_m * np.tan(np.pi / n_walls) * 1.04
    for i in range(n_walls):
        a = 2 * np.pi * i / n_walls
        r_c = radius_m - wall_m / 2
        g = _geom(
            body,
            f"{name}_wall{i}",
            BOX,
            (wall_m / 2, chord / 2, height_m / 2),
            pos=(r_c * np.cos(a), r_c * np.sin(a), height_m / 2),
            rgba=rgba,
            mass=m_wall,
        )
        g.quat = yaw_quat(a)
    if handle:
        _geom(body, f"{name}_handle", BOX, (0.005, 0.012, height_m * 0.3), pos=(0, -(radius_m + 0.012), height_m * 0.55),
              rgba=rgba, mass=0.01)
    return body


def add_box_container(spec, name, pos_bottom, yaw, half_xy_m, height_m, rgba, *, wall_m=0.006, mass=0.3, free=True):
    """An open rectangular box (basket, tray, bin): bottom plus four walls."""
    body = _body(spec, name, pos_bottom, yaw, free)
    hx, hy = half_xy_m
    _geom(body, f"{name}_bottom", BOX, (hx, hy, wall_m / 2), pos=(0, 0, wall_m / 2), rgba=rgba, mass=mass * 0.4)
    m = mass * 0.15
    for i, (px, py, sx, sy) in enumerate(
        [(hx - wall_m / 2, 0, wall_m / 2, hy), (-hx + wall_m / 2, 0, wall_m / 2, hy),
         (0, hy - wall_m / 2, hx, wall_m / 2), (0, -hy + wall_m / 2, hx, wall_m / 2)]
    ):
        _geom(body, f"{name}_wall{i}", BOX, (sx, sy, height_m / 2), pos=(px, py, height_m / 2), rgba=rgba, mass=m)
    return body


def add_beads(spec, prefix, centre_bottom, n, radius_m, rgba, spacing_m, mass=0.003) -> list[str]:
    """``n`` small free spheres stacked in a column grid above ``centre_bottom``; their body names."""
    names = []
    per_layer = 4
    offsets = [(-1, -1), (1, -1), (-1, 1), (1, 1)]
    for i in range(n):
        layer, k = divmod(i, per_layer)
        ox, oy = offsets[k]
        p = np.asarray(centre_bottom, float) + [ox * spacing_m / 2, oy * spacing_m / 2, radius_m + layer * 2.05 * radius_m]
        name = f"{prefix}{i}"
        body = spec.worldbody.add_body(name=name, pos=list(p))
        body.add_freejoint(name=f"{name}_free")
        g = body.add_geom(name=f"{name}_g", type=SPHERE, size=[radius_m, 0, 0], rgba=list(rgba), mass=mass)
        g.friction = [0.5, 0.005, 0.0001]
        g.condim = 3
        names.append(name)
    return names


def add_marker(spec, name, pos, yaw, half_m, rgba, shape: str = "cylinder"):
    """A flat visual-only marker on the table (goal spot, stain); it collides with nothing."""
    body = spec.worldbody.add_body(name=name, pos=list(pos), quat=yaw_quat(yaw))
    gtype = CYL if shape == "cylinder" else BOX
    size = (half_m[0], half_m[2], 0) if shape == "cylinder" else half_m
    g = body.add_geom(name=f"{name}_g", type=gtype, size=list(size), rgba=list(rgba))
    g.contype = 0
    g.conaffinity = 0
    return body


def _shell(body, name, half, wall, rgba, open_side: str = "-x"):
    """A fixed cabinet carcass of half extents ``half`` open on ``open_side`` (local frame)."""
    hx, hy, hz = half
    plates = {
        "top": ((0, 0, hz - wall / 2), (hx, hy, wall / 2)),
        "bottom": ((0, 0, -hz + wall / 2), (hx, hy, wall / 2)),
        "left": ((0, hy - wall / 2, 0), (hx, wall / 2, hz)),
        "right": ((0, -hy + wall / 2, 0), (hx, wall / 2, hz)),
        "+x": ((hx - wall / 2, 0, 0), (wall / 2, hy, hz)),
        "-x": ((-hx + wall / 2, 0, 0), (wall / 2, hy, hz)),
    }
    del plates[open_side]
    for key, (p, s) in plates.items():
        label = {"+x": "back", "-x": "front"}.get(key, key)
        _geom(body, f"{name}_{label}", BOX, s, pos=p, rgba=rgba)


def _handle_bar(body, name, pos, axis: str, length_m, rgba, standoff_m=0.03, bar_r=0.006):
    """A bar handle held off a front face (facing local −x) by two standoffs."""
    x, y, z = pos
    if axis == "y":
        _geom(body, f"{name}_bar", BOX, (bar_r, length_m / 2, bar_r), pos=(x - standoff_m, y, z), rgba=rgba, mass=0.02)
        for s in (-1, 1):
            _geom(body, f"{name}_post{s}", BOX, (standoff_m / 2, 0.005, 0.005),
                  pos=(x - standoff_m / 2, y + s * (length_m / 2 - 0.006), z), rgba=rgba, mass=0.01)
    else:
        _geom(body, f"{name}_bar", BOX, (bar_r, bar_r, length_m / 2), pos=(x - standoff_m, y, z), rgba=rgba, mass=0.02)
        for s in (-1, 1):
            _geom(body, f"{name}_post{s}", BOX, (standoff_m / 2, 0.005, 0.005),
                  pos=(x - standoff_m / 2, y, z + s * (length_m / 2 - 0.006)), rgba=rgba, mass=0.01)


def add_drawer_cabinet(spec, name, pos, yaw, half_m, rgba, handle_rgba, *, travel_m=0.2, drawer_z_frac=0.0):
    """A fixed cabinet whose front (local −x; the task turns it toward the robot) holds one drawer.

    The drawer ``{name}_part`` slides out along local −x on ``{name}_joint`` (0 … travel_m).
    Its handle is a horizontal bar along local y.
    """
    hx, hy, hz = half_m
    wall = 0.012
    body = _body(spec, name, pos, yaw, free=False)
    _shell(body, name, half_m, wall, rgba, open_side="-x")
    dh = hz - wall - 0.004  # drawer half height
    drawer = body.add_body(name=f"{name}_part", pos=[0, 0, 0])
    j = drawer.add_joint(name=f"{name}_joint", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[-1, 0, 0], range=[0, travel_m])
    j.damping = np.array([4.0, 0.0, 0.0]) if np.ndim(j.damping) else 4.0
    j.frictionloss = 0.5
    dx, dy = hx - wall, hy - wall - 0.003
    t = 0.008
    _geom(drawer, f"{name}_front", BOX, (t, hy - 0.002, dh + 0.002), pos=(-hx + t, 0, 0), rgba=rgba, mass=0.2)
    _geom(drawer, f"{name}_dbottom", BOX, (dx - t, dy, t / 2), pos=(0, 0, -dh + t / 2), rgba=rgba, mass=0.1)
    _geom(drawer, f"{name}_dback", BOX, (t / 2, dy, dh * 0.7), pos=(dx - t, 0, -dh * 0.3), rgba=rgba, mass=0.05)
    for s in (-1, 1):
        _geom(drawer, f"{name}_dside{s}", BOX, (dx - t, t / 2, dh * 0.7), pos=(0, s * (dy - t / 2), -dh * 0.3), rgba=rgba, mass=0.05)
    _handle_bar(drawer, f"{name}_handle", (-hx, 0, 0), "y", min(0.1, 1.2 * hy), handle_rgba)
    return body


def add_sliding_door_cabinet(spec, name, pos, yaw, half_m, rgba, door_rgba, handle_rgba, *, travel_frac=0.45):
    """A fixed cabinet with a front door panel sliding along local +y on ``{name}_joint``.

    The panel covers the opening at rest and slides ``travel_frac`` of the cabinet width.
    The handle is a vertical bar near the panel's −y edge.
    """
    hx, hy, hz = half_m
    wall = 0.012
    body = _body(spec, name, pos, yaw, free=False)
    _shell(body, name, half_m, wall, rgba, open_side="-x")
    travel = 2 * hy * travel_frac
    door = body.add_body(name=f"{name}_part", pos=[-hx - 0.008, 0, 0])
    j = door.add_joint(name=f"{name}_joint", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 1, 0], range=[0, travel])
    j.damping = np.array([4.0, 0.0, 0.0]) if np.ndim(j.damping) else 4.0
    j.frictionloss = 0.5
    _geom(door, f"{name}_panel", BOX, (0.006, hy * 0.55, hz - 0.004), pos=(0, -hy * 0.45, 0), rgba=door_rgba, mass=0.3)
    _handle_bar(door, f"{name}_handle", (-0.006, -hy * 0.85, 0), "z", min(0.1, 1.2 * hz), handle_rgba, standoff_m=0.028)
    # Rails keep the panel in its plane.
    for s in (-1, 1):
        _geom(body, f"{name}_rail{s}", BOX, (0.012, hy, 0.004), pos=(-hx - 0.008, 0, s * (hz + 0.004)), rgba=rgba)
    return body


def add_sliding_lid_box(spec, name, pos, yaw, half_m, rgba, lid_rgba, handle_rgba, *, travel_frac=0.6):
    """A fixed box whose flat lid slides along local +y on ``{name}_joint``; a knob on top."""
    hx, hy, hz = half_m
    wall = 0.01
    body = _body(spec, name, pos, yaw, free=False)
    _shell(body, name, half_m, wall, rgba, open_side="top")
    travel = 2 * hy * travel_frac
    lid = body.add_body(name=f"{name}_part", pos=[0, 0, hz + 0.006])
    j = lid.add_joint(name=f"{name}_joint", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 1, 0], range=[0, travel])
    j.damping = np.array([4.0, 0.0, 0.0]) if np.ndim(j.damping) else 4.0
    j.frictionloss = 0.5
    _geom(lid, f"{name}_lid", BOX, (hx, hy, 0.006), rgba=lid_rgba, mass=0.15)
    _geom(lid, f"{name}_knob", BOX, (0.012, 0.012, 0.02), pos=(0, -hy * 0.5, 0.026), rgba=handle_rgba, mass=0.02)
    for s in (-1, 1):
        _geom(body, f"{name}_rail{s}", BOX, (0.006, hy * 1.6, 0.012), pos=(s * (hx + 0.006), hy * 0.6, hz + 0.006),
              rgba=rgba)
    return body


def add_hinged_door_cabinet(spec, name, pos, yaw, half_m, rgba, door_rgba, handle_rgba, *, hinge_side: int = 1,
                            range_rad=1.7):
    """A fixed cabinet with a front door on a vertical hinge at local y = hinge_side·hy.

    ``{name}_joint`` opens the door outward (toward local −x) from 0 to ``range_rad``; the
    vertical bar handle sits near the free edge.
    """
    hx, hy, hz = half_m
    wall = 0.012
    body = _body(spec, name, pos, yaw, free=False)
    _shell(body, name, half_m, wall, rgba, open_side="-x")
    s = float(np.sign(hinge_side))
    door = body.add_body(name=f"{name}_part", pos=[-hx - 0.007, s * hy, 0])
    j = door.add_joint(name=f"{name}_joint", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, -s], range=[0, range_rad])
    j.damping = np.array([0.5, 0.0, 0.0]) if np.ndim(j.damping) else 0.5
    j.frictionloss = 0.1
    _geom(door, f"{name}_panel", BOX, (0.006, hy, hz), pos=(0, -s * hy, 0), rgba=door_rgba, mass=0.3)
    _handle_bar(door, f"{name}_handle", (-0.006, -s * hy * 1.7, 0), "z", min(0.1, 1.2 * hz), handle_rgba,
                standoff_m=0.03)
    return body


def add_hinged_lid_chest(spec, name, pos, yaw, half_m, rgba, lid_rgba, handle_rgba, *, range_rad=1.9):
    """A fixed chest whose lid hinges on its back top edge (local +x); a bar handle on the front edge."""
    hx, hy, hz = half_m
    wall = 0.01
    body = _body(spec, name, pos, yaw, free=False)
    _shell(body, name, half_m, wall, rgba, open_side="top")
    lid = body.add_body(name=f"{name}_part", pos=[hx, 0, hz + 0.006])
    j = lid.add_joint(name=f"{name}_joint", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0], range=[0, range_rad])
    j.damping = np.array([0.3, 0.0, 0.0]) if np.ndim(j.damping) else 0.3
    j.frictionloss = 0.05
    _geom(lid, f"{name}_lid", BOX, (hx, hy, 0.006), pos=(-hx, 0, 0), rgba=lid_rgba, mass=0.2)
    # Handle: a horizontal bar along y, standing off the front edge by posts.
    _geom(lid, f"{name}_handle_bar", BOX, (0.006, min(0.05, hy * 0.6), 0.006), pos=(-2 * hx - 0.03, 0, 0.0),
          rgba=handle_rgba, mass=0.02)
    for sgn in (-1, 1):
        _geom(lid, f"{name}_handle_post{sgn}", BOX, (0.015, 0.005, 0.004),
              pos=(-2 * hx - 0.015, sgn * min(0.045, hy * 0.55), 0.0), rgba=handle_rgba, mass=0.01)
    return body
