"""Object builders: primitives, containers and articulated fixtures added to an MjSpec.

Every builder adds one root body named ``name`` (plus, for articulated fixtures, a moving
part ``{name}_part`` with its joint ``{name}_joint``; a fixture of several parts, the stepped
drawer cabinet, names them per section) and returns it; the task keeps a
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
    "add_stepped_drawer_cabinet",
    "add_sliding_door_cabinet",
    "add_sliding_lid_box",
    "add_hinged_door_cabinet",
    "add_hinged_lid_chest",
    "JointDynamics",
    "SLIDE_DYNAMICS",
    "HINGE_DYNAMICS",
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
        part_of: for a moving part, the root body of the fixture that owns it (a fixture with
            several parts, such as a cabinet with two drawers); empty otherwise, where the
            ``{fixture body}_part`` naming links a fixture's one part.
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
    part_of: str = ""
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
            "part_of": self.part_of,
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
    stiff: bool = False,
):
    """A cup, bowl, pot or glass: a disc bottom and ``n_walls`` box staves.

    ``pos_bottom`` is the centre of the outside bottom face. With ``handle`` a mug handle is
    added on the local −y side (grasps approach from +y or the front, never the handle).
    """
    body = _body(spec, name, pos_bottom, yaw, free)
    m_wall = mass * 0.75 / n_walls
    bottom_m = max(wall_m, 0.008)
    _geom(
        body, f"{name}_bottom", CYL, (radius_m, bottom_m / 2, 0), pos=(0, 0, bottom_m / 2), rgba=rgba, mass=mass * 0.25
    )
    chord = 2 * radius_m * np.tan(np.pi / n_walls) * 1.04
    for i in range(n_walls):
        a = 2 * np.pi * i / n_walls
        r_c = radius_m - wall_m / 2
        g = _geom(
            body,
            f"{name}_wall{i}",
            BOX,
            (wall_m / 2, chord / 2, (height_m - bottom_m) / 2),
            pos=(r_c * np.cos(a), r_c * np.sin(a), (height_m + bottom_m) / 2),
            rgba=rgba,
            mass=m_wall,
        )
        g.quat = yaw_quat(a)
    if stiff:
        # Side grasps squeeze the staves: stiffer contacts keep the fingers from sinking in.
        # A grippy surface (μ = 1.5) holds the tipping cup with a gentle squeeze.
        for g in body.geoms:
            g.solref = [0.005, 1.0]
            g.friction = [1.5, 0.005, 0.0001]
    if handle:
        _geom(
            body,
            f"{name}_handle",
            BOX,
            (0.005, 0.012, height_m * 0.3),
            pos=(0, -(radius_m + 0.012), height_m * 0.55),
            rgba=rgba,
            mass=0.01,
        )
    return body


def add_box_container(spec, name, pos_bottom, yaw, half_xy_m, height_m, rgba, *, wall_m=0.006, mass=0.3, free=True):
    """An open rectangular box (basket, tray, bin): bottom plus four walls."""
    body = _body(spec, name, pos_bottom, yaw, free)
    hx, hy = half_xy_m
    bottom_m = max(wall_m, 0.008)
    _geom(body, f"{name}_bottom", BOX, (hx, hy, bottom_m / 2), pos=(0, 0, bottom_m / 2), rgba=rgba, mass=mass * 0.4)
    m = mass * 0.15
    for i, (px, py, sx, sy) in enumerate(
        [
            (hx - wall_m / 2, 0, wall_m / 2, hy),
            (-hx + wall_m / 2, 0, wall_m / 2, hy),
            (0, hy - wall_m / 2, hx, wall_m / 2),
            (0, -hy + wall_m / 2, hx, wall_m / 2),
        ]
    ):
        _geom(
            body,
            f"{name}_wall{i}",
            BOX,
            (sx, sy, (height_m - bottom_m) / 2),
            pos=(px, py, (height_m + bottom_m) / 2),
            rgba=rgba,
            mass=m,
        )
    return body


def add_beads(spec, prefix, centre_bottom, n, radius_m, rgba, spacing_m, mass=0.003) -> list[str]:
    """``n`` small free spheres stacked in a column grid above ``centre_bottom``; their body names."""
    names = []
    per_layer = 4
    offsets = [(-1, -1), (1, -1), (-1, 1), (1, 1)]
    for i in range(n):
        layer, k = divmod(i, per_layer)
        ox, oy = offsets[k]
        p = np.asarray(centre_bottom, float) + [
            ox * spacing_m / 2,
            oy * spacing_m / 2,
            radius_m + layer * 2.05 * radius_m,
        ]
        name = f"{prefix}{i}"
        body = spec.worldbody.add_body(name=name, pos=list(p))
        body.add_freejoint(name=f"{name}_free")
        g = body.add_geom(name=f"{name}_g", type=SPHERE, size=[radius_m, 0, 0], rgba=list(rgba), mass=mass)
        # Rolling friction stops a bead within a few centimetres instead of letting it roll
        # out of a shallow container.
        g.friction = [0.25, 0.005, 0.0003]
        g.condim = 6
        # Stiff contacts (time constant 2 × timestep): with MuJoCo's default 20 ms a bead
        # landing at 1.5 m/s sinks through a thin container bottom.
        g.solref = [0.004, 1.0]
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


@dataclass(frozen=True)
class JointDynamics:
    """Passive dynamics of an articulation's joint.

    Attributes:
        damping: viscous damping, N·s/m (slide) or N·m·s/rad (hinge).
        frictionloss: dry friction, N (slide) or N·m (hinge); holds a part where it is left.
        armature: added inertia, kg (slide) or kg·m² (hinge); keeps light parts stable.
    """

    damping: float = 4.0
    frictionloss: float = 0.5
    armature: float = 0.01

    def __post_init__(self) -> None:
        if min(self.damping, self.frictionloss, self.armature) < 0:
            raise ValueError(f"joint dynamics must be non-negative, got {self}")


SLIDE_DYNAMICS = JointDynamics(damping=4.0, frictionloss=0.5, armature=0.01)
HINGE_DYNAMICS = JointDynamics(damping=0.4, frictionloss=0.08, armature=0.002)
"""Defaults: a part moves freely under the gripper but stays where it is released."""


def _articulate(spec, part, name: str, jtype, axis, range_, dyn: JointDynamics):
    """Joint ``{name}_joint`` of the moving part; the part never collides with its own carcass.

    (MuJoCo's parent filter does not cover a static carcass, which is welded to the world:
    the part's motion is the joint's alone, so carcass–part contacts are excluded.)
    """
    spec.add_exclude(bodyname1=name, bodyname2=part.name)
    j = part.add_joint(name=f"{name}_joint", type=jtype, axis=list(axis), range=list(range_))
    j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
    j.damping = np.array([dyn.damping, 0.0, 0.0]) if np.ndim(j.damping) else dyn.damping
    j.frictionloss = dyn.frictionloss
    j.armature = dyn.armature
    return j


def _shell(body, name, half, wall, rgba, open_side: str = "-x"):
    """A fixed carcass of half extents ``half`` (centred on the body) open on ``open_side``.

    ``open_side`` is ``"-x"`` (the front, which faces local −x), ``"top"`` or any other
    plate key; the remaining five plates are boxes ``{name}_{top,bottom,left,right,back,front}``.
    """
    hx, hy, hz = half
    plates = {
        "top": ((0, 0, hz - wall / 2), (hx, hy, wall / 2)),
        "bottom": ((0, 0, -hz + wall / 2), (hx, hy, wall / 2)),
        "left": ((0, hy - wall / 2, 0), (hx, wall / 2, hz)),
        "right": ((0, -hy + wall / 2, 0), (hx, wall / 2, hz)),
        "+x": ((hx - wall / 2, 0, 0), (wall / 2, hy, hz)),
        "-x": ((-hx + wall / 2, 0, 0), (wall / 2, hy, hz)),
    }
    if open_side not in plates:
        raise ValueError(f"open_side must be one of {sorted(plates)}, got {open_side!r}")
    del plates[open_side]
    for key, (p, s) in plates.items():
        label = {"+x": "back", "-x": "front"}.get(key, key)
        _geom(body, f"{name}_{label}", BOX, s, pos=p, rgba=rgba)


def _handle_bar(body, name, mount, axis: str, length_m, rgba, standoff_m=0.035, bar_r=0.007):
    """A round bar handle ``{name}_bar`` held off a face that faces local −x, on two posts.

    Args:
        mount: (3,) point of the face (local frame) the handle's middle stands on.
        axis: ``"y"`` (a horizontal bar along the face) or ``"z"`` (a vertical bar).
        length_m: bar length; standoff_m: face to bar axis; bar_r: bar radius.
    Returns:
        (3,) the bar's centre in the body frame. The bar is a cylinder (geom z = its axis):
        a gripper pinching it can let it turn between the pads.
    """
    x, y, z = mount
    centre = (x - standoff_m, y, z)
    quat = [0.7071068, -0.7071068, 0.0, 0.0] if axis == "y" else [1.0, 0.0, 0.0, 0.0]
    if axis not in ("y", "z"):
        raise ValueError(f"handle axis must be 'y' or 'z', got {axis!r}")
    g = _geom(body, f"{name}_bar", CYL, (bar_r, length_m / 2, 0), pos=centre, rgba=rgba, mass=0.03)
    g.quat = quat
    post_half = ((standoff_m - bar_r) / 2 + 0.001, 0.005, 0.005)
    for s in (-1, 1):
        off = s * (length_m / 2 - 0.007)
        p = (x - post_half[0], y + off, z) if axis == "y" else (x - post_half[0], y, z + off)
        _geom(body, f"{name}_post{'ab'[s > 0]}", BOX, post_half, pos=p, rgba=rgba, mass=0.005)
    return centre


def add_drawer_cabinet(
    spec,
    name,
    pos,
    yaw,
    half_m,
    rgba,
    handle_rgba,
    *,
    drawer_h_m=0.09,
    travel_m=0.12,
    handle_len_m=0.1,
    standoff_m=0.05,
    handle_drop_m=0.035,
    lip_m=0.015,
    front_t_m=0.016,
    dynamics: JointDynamics = SLIDE_DYNAMICS,
    parent=None,
):
    """A fixed cabinet (carcass centred at ``pos``) with a top drawer in its front (local −x).

    ``parent`` (a body; default the world) makes the cabinet a section of a larger fixture
    (``pos`` and ``yaw`` then in the parent's frame).

    The drawer ``{name}_part`` slides out along local −x on ``{name}_joint`` (0 … travel_m).
    Its front overlays the carcass edges and rises ``lip_m`` above the top (the camera,
    which faces the robot, sees that edge and the handle over the carcass); below the drawer
    a fixed panel closes the front. The handle is a horizontal bar along local y,
    ``handle_drop_m`` below the drawer front's top edge, ``standoff_m`` off its face.
    """
    hx, hy, hz = half_m
    wall = 0.012
    if not 0.05 <= drawer_h_m <= 2 * hz - wall:
        raise ValueError(f"drawer_h_m must lie in [0.05, {2 * hz - wall:.3f}] for this carcass, got {drawer_h_m}")
    if not 0 < travel_m < 2 * hx:
        raise ValueError(f"travel_m must lie in (0, {2 * hx:.3f}), got {travel_m}")
    body = _body(spec, name, pos, yaw, free=False, parent=parent)
    _shell(body, name, half_m, wall, rgba, open_side="-x")
    z_div = hz - drawer_h_m  # top of the divider under the drawer
    lower_h = z_div + hz
    if lower_h > 0.01:
        _geom(
            body,
            f"{name}_lower_front",
            BOX,
            (front_t_m / 2, hy, lower_h / 2 - 0.001),
            pos=(-hx - front_t_m / 2, 0, -hz + lower_h / 2),
            rgba=rgba,
        )
        _geom(body, f"{name}_divider", BOX, (hx - wall, hy - wall, wall / 2), pos=(0, 0, z_div - wall / 2), rgba=rgba)
    drawer = body.add_body(name=f"{name}_part", pos=[0, 0, 0])
    _articulate(spec, drawer, name, mujoco.mjtJoint.mjJNT_SLIDE, (-1, 0, 0), (0, travel_m), dynamics)
    f_lo, f_hi = z_div + 0.002, hz + lip_m
    _geom(
        drawer,
        f"{name}_dfront",
        BOX,
        (front_t_m / 2, hy - 0.002, (f_hi - f_lo) / 2),
        pos=(-hx - front_t_m / 2, 0, (f_hi + f_lo) / 2),
        rgba=rgba,
        mass=0.15,
    )
    t = 0.006
    inner_lo = z_div + 0.004
    inner_h = hz - wall - 0.006 - inner_lo
    dx, dy = hx - wall / 2 - 0.004, hy - wall - 0.004  # drawer box half depth and width
    cx = -hx + dx  # box spans from the front (x = -hx) backward
    _geom(drawer, f"{name}_dbottom", BOX, (dx, dy, t / 2), pos=(cx, 0, inner_lo + t / 2), rgba=rgba, mass=0.08)
    _geom(
        drawer,
        f"{name}_dback",
        BOX,
        (t / 2, dy, inner_h / 2),
        pos=(cx + dx - t / 2, 0, inner_lo + inner_h / 2),
        rgba=rgba,
        mass=0.04,
    )
    for s in (-1, 1):
        _geom(
            drawer,
            f"{name}_dside{'ab'[s > 0]}",
            BOX,
            (dx, t / 2, inner_h / 2),
            pos=(cx, s * (dy - t / 2), inner_lo + inner_h / 2),
            rgba=rgba,
            mass=0.04,
        )
    _handle_bar(
        drawer,
        f"{name}_handle",
        (-hx - front_t_m, 0, f_hi - handle_drop_m),
        "y",
        handle_len_m,
        handle_rgba,
        standoff_m=standoff_m,
    )
    return body


def add_stepped_drawer_cabinet(spec, name, pos, yaw, depth_half_m, sections, rgba, handle_rgba, **drawer_kw):
    """A fixed cabinet of sections side by side, each of its own height with a drawer at its top.

    Stacked drawers face the robot, so a camera behind the cabinet (looking back at the
    robot) sees only the top one; side by side, every drawer's front rises over its own
    section's top where that camera sees it, and heights tell the drawers apart.

    Args:
        pos: (3,) centre of the footprint on the floor (the table top), in the world frame.
        depth_half_m: half depth (local x) of every section; fronts face local −x.
        sections: (suffix, half width, half height) per section, laid out from local +y to
            −y. Section ``{name}_{suffix}`` is an :func:`add_drawer_cabinet` child of the
            root body ``name`` (no geoms of its own): drawer ``{name}_{suffix}_part`` on
            slide joint ``{name}_{suffix}_joint``, handle ``{name}_{suffix}_handle_bar``.
        drawer_kw: :func:`add_drawer_cabinet` keywords shared by every section.
    """
    if len(sections) < 1 or len({s[0] for s in sections}) != len(sections):
        raise ValueError(f"sections need distinct suffixes, got {[s[0] for s in sections]}")
    body = _body(spec, name, pos, yaw, free=False)
    y = sum(hy for _, hy, _ in sections)
    for suffix, hy, hz in sections:
        add_drawer_cabinet(
            spec,
            f"{name}_{suffix}",
            (0.0, y - hy, hz),
            0.0,
            (depth_half_m, hy, hz),
            rgba,
            handle_rgba,
            parent=body,
            **drawer_kw,
        )
        y -= 2 * hy
    return body


def add_sliding_door_cabinet(
    spec,
    name,
    pos,
    yaw,
    half_m,
    rgba,
    door_rgba,
    handle_rgba,
    *,
    slide_sign: int = 1,
    lip_m=0.03,
    handle_len_m=0.1,
    standoff_m=0.035,
    handle_z_frac=0.6,
    dynamics: JointDynamics = SLIDE_DYNAMICS,
):
    """A fixed cabinet with two front panels: one fixed, one ``{name}_part`` sliding over it.

    The fixed panel covers the half of the opening toward ``slide_sign``·y, the sliding panel
    (in a front track) the other half; ``{name}_joint`` slides it along ``slide_sign``·y by
    hy − 1 cm, uncovering its half. The panels rise ``lip_m`` above the carcass so the
    camera sees their upper edge from behind. The handle is a vertical bar near the
    sliding panel's outer edge, at ``handle_z_frac`` of the carcass height.
    """
    if slide_sign not in (-1, 1):
        raise ValueError(f"slide_sign must be +1 or -1, got {slide_sign}")
    hx, hy, hz = half_m
    wall = 0.012
    t = 0.012
    s = float(slide_sign)
    body = _body(spec, name, pos, yaw, free=False)
    _shell(body, name, half_m, wall, rgba, open_side="-x")
    z_lo, z_hi = -hz + 0.013, hz + lip_m
    hz_p, zc = (z_hi - z_lo) / 2, (z_hi + z_lo) / 2
    _geom(body, f"{name}_fixed_panel", BOX, (t / 2, hy / 2, hz_p), pos=(-hx - t / 2, s * hy / 2, zc), rgba=door_rgba)
    _geom(body, f"{name}_rail", BOX, (t + 0.002, hy, 0.006), pos=(-hx - t - 0.002, 0, -hz + 0.006), rgba=rgba)
    travel = hy - 0.01
    w = hy + 0.01  # sliding panel width
    door = body.add_body(name=f"{name}_part", pos=[-hx - 1.5 * t - 0.002, 0, 0])
    _articulate(spec, door, name, mujoco.mjtJoint.mjJNT_SLIDE, (0, s, 0), (0, travel), dynamics)
    _geom(door, f"{name}_panel", BOX, (t / 2, w / 2, hz_p), pos=(0, -s * (hy - w / 2), zc), rgba=door_rgba, mass=0.25)
    _handle_bar(
        door,
        f"{name}_handle",
        (-t / 2, -s * (hy - 0.035), -hz + 2 * hz * handle_z_frac),
        "z",
        handle_len_m,
        handle_rgba,
        standoff_m=standoff_m,
    )
    return body


def add_sliding_lid_box(
    spec,
    name,
    pos,
    yaw,
    half_m,
    rgba,
    lid_rgba,
    handle_rgba,
    *,
    slide_sign: int = 1,
    travel_frac=0.6,
    knob_half_m=(0.012, 0.012, 0.013),
    dynamics: JointDynamics = SLIDE_DYNAMICS,
):
    """A fixed open-top box whose flat lid ``{name}_part`` slides along ``slide_sign``·y.

    ``{name}_joint`` runs 0 … travel_frac·2hy on side rails that extend past the box; a
    square knob on top near the lid's trailing end is grasped from above.
    """
    if slide_sign not in (-1, 1):
        raise ValueError(f"slide_sign must be +1 or -1, got {slide_sign}")
    if not 0.2 <= travel_frac <= 0.9:
        raise ValueError(f"travel_frac must lie in [0.2, 0.9], got {travel_frac}")
    hx, hy, hz = half_m
    wall = 0.01
    lid_t = 0.012
    s = float(slide_sign)
    body = _body(spec, name, pos, yaw, free=False)
    _shell(body, name, half_m, wall, rgba, open_side="top")
    travel = 2 * hy * travel_frac
    rail_half = hy + travel / 2
    for k in (-1, 1):
        _geom(
            body,
            f"{name}_rail{'ab'[k > 0]}",
            BOX,
            (0.005, rail_half, 0.009),
            pos=(k * (hx + 0.005), s * travel / 2, hz + 0.003),
            rgba=rgba,
        )
    lid = body.add_body(name=f"{name}_part", pos=[0, 0, hz + lid_t / 2])
    _articulate(spec, lid, name, mujoco.mjtJoint.mjJNT_SLIDE, (0, s, 0), (0, travel), dynamics)
    _geom(lid, f"{name}_lid", BOX, (hx, hy, lid_t / 2), rgba=lid_rgba, mass=0.12)
    kx, ky, kz = knob_half_m
    _geom(lid, f"{name}_knob", BOX, (kx, ky, kz), pos=(0, -s * hy * 0.55, lid_t / 2 + kz), rgba=handle_rgba, mass=0.02)
    return body


def add_hinged_door_cabinet(
    spec,
    name,
    pos,
    yaw,
    half_m,
    rgba,
    door_rgba,
    handle_rgba,
    *,
    hinge_side: int = 1,
    range_rad=1.65,
    lip_m=0.02,
    panel_frac=0.0,
    panel_rgba=None,
    window_rgba=None,
    handle_len_m=0.1,
    standoff_m=0.035,
    handle_inset_m=0.03,
    handle_z_frac=0.6,
    dynamics: JointDynamics = HINGE_DYNAMICS,
):
    """A fixed cabinet whose front door ``{name}_part`` swings out on a vertical hinge.

    The hinge runs along the door's outer edge at local y = hinge_side·hy; ``{name}_joint``
    opens the door toward local −x from 0 to ``range_rad``. With ``panel_frac`` > 0 a fixed
    panel (a microwave's controls) takes that fraction of the front on the free side. A
    ``window_rgba`` adds a dark window to the door (visual only). The vertical bar handle
    sits ``handle_inset_m`` from the free edge at ``handle_z_frac`` of the height; the door
    rises ``lip_m`` above the carcass so the camera sees its upper edge.
    """
    if hinge_side not in (-1, 1):
        raise ValueError(f"hinge_side must be +1 or -1, got {hinge_side}")
    if not 0 <= panel_frac <= 0.45:
        raise ValueError(f"panel_frac must lie in [0, 0.45], got {panel_frac}")
    hx, hy, hz = half_m
    wall = 0.012
    t = 0.014
    s = float(hinge_side)
    body = _body(spec, name, pos, yaw, free=False)
    _shell(body, name, half_m, wall, rgba, open_side="-x")
    w = 2 * hy * (1 - panel_frac)  # door width
    z_lo, z_hi = -hz + 0.005, hz + lip_m
    if panel_frac > 0:
        pw = 2 * hy - w
        _geom(
            body,
            f"{name}_panel",
            BOX,
            (t / 2, pw / 2, (z_hi - z_lo) / 2),
            pos=(-hx - t / 2, -s * (hy - pw / 2), (z_hi + z_lo) / 2),
            rgba=panel_rgba or rgba,
        )
    door = body.add_body(name=f"{name}_part", pos=[-hx - t, s * hy, 0])
    _articulate(spec, door, name, mujoco.mjtJoint.mjJNT_HINGE, (0, 0, -s), (0, range_rad), dynamics)
    _geom(
        door,
        f"{name}_door",
        BOX,
        (t / 2, w / 2 - 0.001, (z_hi - z_lo) / 2),
        pos=(t / 2, -s * w / 2, (z_hi + z_lo) / 2),
        rgba=door_rgba,
        mass=0.3,
    )
    if window_rgba is not None:
        g = _geom(
            door,
            f"{name}_window",
            BOX,
            (0.001, w * 0.3, (z_hi - z_lo) * 0.3),
            pos=(-0.001, -s * w * 0.45, (z_hi + z_lo) / 2),
            rgba=window_rgba,
        )
        g.contype = 0
        g.conaffinity = 0
    _handle_bar(
        door,
        f"{name}_handle",
        (0, -s * (w - handle_inset_m), -hz + 2 * hz * handle_z_frac),
        "z",
        handle_len_m,
        handle_rgba,
        standoff_m=standoff_m,
    )
    return body


def add_hinged_lid_chest(
    spec,
    name,
    pos,
    yaw,
    half_m,
    rgba,
    lid_rgba,
    handle_rgba,
    *,
    range_rad=1.9,
    handle_len_m=0.1,
    standoff_m=0.035,
    dynamics: JointDynamics = HINGE_DYNAMICS,
):
    """A fixed open-top chest whose lid ``{name}_part`` hinges on the back top edge (local +x).

    ``{name}_joint`` (axis local +y) lifts the front edge from 0 to ``range_rad``; past
    vertical the lid's weight keeps it open. The handle is a horizontal bar along y standing
    off the lid's front edge.
    """
    hx, hy, hz = half_m
    wall = 0.01
    lid_t = 0.012
    over = 0.008  # lid overhang at the front and sides
    body = _body(spec, name, pos, yaw, free=False)
    _shell(body, name, half_m, wall, rgba, open_side="top")
    lid = body.add_body(name=f"{name}_part", pos=[hx, 0, hz])
    _articulate(spec, lid, name, mujoco.mjtJoint.mjJNT_HINGE, (0, 1, 0), (0, range_rad), dynamics)
    _geom(
        lid,
        f"{name}_lid",
        BOX,
        (hx + over / 2, hy + over, lid_t / 2),
        pos=(-hx - over / 2, 0, lid_t / 2),
        rgba=lid_rgba,
        mass=0.2,
    )
    _handle_bar(
        lid, f"{name}_handle", (-2 * hx - over, 0, lid_t / 2), "y", handle_len_m, handle_rgba, standoff_m=standoff_m
    )
    return body
