"""Scene model: a box-shaped corridor or room, recesses, obstacles, wall-mounted things, lights.

World coordinates are metres: ``x`` across (0 at the left wall, ``width`` at the right), ``y`` up
(0 at the floor, ``height`` at the ceiling), ``z`` along (0 at the back wall, ``length`` at the
front wall).  A camera at yaw 0 looks along ``+z`` with ``+x`` to its right.

What is labelled what (the paper's rule, section IV): the floor is FLOOR, the ceiling CEILING,
every wall WALL, and so are things mounted flush on a wall (doors, pictures, notice boards,
skirting) and the faces of a recess (an opening in a side wall: its back and side walls are
WALL, its floor FLOOR, its top CEILING).  Everything standing in the space is OBJECT, including
flat boards leaning against a wall.

Why one module of ~540 lines: the scene data classes and the builders of each scene kind
(corridor, room, building) are one vocabulary; the builders are a list of small functions over
the same data classes and would only import them back from a second module.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from monoobs.labels import CEILING, FLOOR, OBJECT, WALL

SCENE_KINDS = ("corridor", "room")
SIDES = ("left", "right", "back", "front")


@dataclass(frozen=True)
class Box:
    """A box part of an obstacle: corners ``lo`` and ``hi`` (x, y, z) in metres, turned by
    ``yaw`` radians about the vertical axis through its centre (positive: its +z face turns
    towards +x, as a camera's yaw)."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    material: str = "cardboard"
    group: int = 0
    kind: str = "box"
    yaw: float = 0.0

    @property
    def centre(self) -> tuple[float, float, float]:
        return tuple((a + b) / 2 for a, b in zip(self.lo, self.hi, strict=True))  # type: ignore[return-value]

    def corners(self) -> np.ndarray:
        """The 8 world corners ``(8, 3)``; corner ``i`` takes ``hi`` on axis ``k`` if bit ``k`` is set."""
        c = np.array([[self.hi[k] if i >> k & 1 else self.lo[k] for k in range(3)] for i in range(8)],
                     np.float64)
        if self.yaw:
            cx, _, cz = self.centre
            x, z = c[:, 0] - cx, c[:, 2] - cz
            cs, sn = math.cos(self.yaw), math.sin(self.yaw)
            c[:, 0], c[:, 2] = cx + cs * x + sn * z, cz - sn * x + cs * z
        return c


@dataclass(frozen=True)
class Cylinder:
    """A vertical cylinder standing on ``y0``: axis at ``(x, z)``, ``radius``, top at ``y1``."""

    x: float
    z: float
    radius: float
    y0: float
    y1: float
    material: str = "plastic"
    group: int = 0
    kind: str = "cylinder"

    @property
    def lo(self) -> tuple[float, float, float]:
        return (self.x - self.radius, self.y0, self.z - self.radius)

    @property
    def hi(self) -> tuple[float, float, float]:
        return (self.x + self.radius, self.y1, self.z + self.radius)


@dataclass(frozen=True)
class Opening:
    """A recess (doorway, alcove) in the ``left`` or ``right`` wall: ``z0..z1``, up to ``top``."""

    side: str
    z0: float
    z1: float
    top: float
    depth: float


@dataclass(frozen=True)
class WallItem:
    """A door, picture or window painted on a wall (``kind``: door, picture, window): ``u0..u1`` along it, ``v0..v1`` above the floor.

    ``u`` is ``z`` on the left/right walls and ``x`` on the back/front walls.
    """

    side: str
    kind: str
    u0: float
    u1: float
    v0: float
    v1: float


@dataclass(frozen=True)
class Light:
    """A ceiling luminaire at ``(x, y, z)``; ``size`` is its (x, z) extent, ``power`` its output."""

    x: float
    y: float
    z: float
    size: tuple[float, float] = (0.3, 1.2)
    power: float = 8.0


@dataclass(frozen=True)
class PathSpec:
    """The camera's loop: a rounded rectangle ``x0..x1`` by ``z0..z1`` with corner ``radius``.

    ``speed`` is the walking speed in m/s, ``height`` the camera height, ``clockwise`` the sense.
    """

    x0: float
    z0: float
    x1: float
    z1: float
    radius: float
    speed: float = 0.8
    height: float = 1.1
    clockwise: bool = False


@dataclass
class Scene:
    """Everything the renderer needs; all fields are plain data (see :meth:`describe`)."""

    kind: str = "box"
    width: float = 3.0
    height: float = 2.8
    length: float = 10.0
    wall_material: str = "paint"
    floor_material: str = "floor_tiles"
    ceiling_material: str = "acoustic"
    obstacles: tuple[Box | Cylinder, ...] = ()
    openings: tuple[Opening, ...] = ()
    wall_items: tuple[WallItem, ...] = ()
    lights: tuple[Light, ...] = ()
    ambient: float = 0.5
    light_level: float = 1.0
    path: PathSpec | None = None
    seed: int = 0
    texel_density: float = 128.0
    #: the building's seed when the scene is one of a building's (shared wall / floor / ceiling
    #: materials and colours); ``None``: the scene's own palette (from ``seed``)
    palette_seed: int | None = None
    #: a randomised palette's mean albedo (RGB) per surface class (``"wall"``, ``"floor"``,
    #: ``"ceiling"``) and per obstacle material (``"object GROUP MATERIAL"``); ``None``: the
    #: materials' own colours (see ``monoobs.synth.randomise``)
    tints: dict[str, tuple[float, float, float]] | None = None
    _cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        if min(self.width, self.height, self.length) <= 0:
            raise ValueError("scene width, height and length must be > 0")
        if self.path is None:
            c = self.width / 2
            self.path = PathSpec(c - 0.01, 0.5, c + 0.01, max(self.length - 0.5, 0.52), 0.01)

    @property
    def bounds(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        return (0.0, 0.0, 0.0), (self.width, self.height, self.length)

    def describe(self) -> dict[str, Any]:
        """A JSON-ready description (for the manifest)."""
        d = {k: v for k, v in asdict(self).items() if k != "_cache"}
        if d["tints"] is None:  # unrandomised scenes describe themselves as before
            del d["tints"]
        d["obstacles"] = [{**asdict(o), "label": "object"} for o in self.obstacles]
        d["n_obstacles"] = len({o.group for o in self.obstacles})
        return d


#: label of each class of surface
SURFACE_LABELS = {"wall": WALL, "floor": FLOOR, "ceiling": CEILING, "object": OBJECT}


# -- procedural layouts --------------------------------------------------------------------------
def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(lo + (hi - lo) * rng.random())


def _pick(rng: np.random.Generator, options: list[str] | tuple[str, ...],
          p: list[float] | None = None) -> str:
    return str(options[int(rng.choice(len(options), p=p))])


_OBJ_MATS = ("cardboard", "wood", "plastic", "fabric", "metal", "paint")


def _object_parts(rng: np.random.Generator, kind: str, x0: float, x1: float, z: float,
                  depth_max: float, group: int, height: float) -> list[Box | Cylinder]:
    """Parts of one obstacle of ``kind`` whose footprint lies in ``x0..x1`` starting at ``z``."""
    avail = x1 - x0
    parts: list[Box | Cylinder] = []
    if kind == "box":
        w = min(_u(rng, 0.3, 0.9), avail)
        d = _u(rng, 0.3, min(0.9, depth_max))
        h = _u(rng, 0.25, 1.1)
        xa = x0 + _u(rng, 0, avail - w)
        parts.append(Box((xa, 0.0, z), (xa + w, h, z + d), _pick(rng, ("cardboard", "cardboard", "wood", "plastic", "paint")), group, "box"))
        if rng.random() < 0.4:  # a smaller box stacked on top
            w2, d2, h2 = w * _u(rng, 0.5, 0.9), d * _u(rng, 0.5, 0.9), _u(rng, 0.2, 0.5)
            xb, zb = xa + _u(rng, 0, w - w2), z + _u(rng, 0, d - d2)
            parts.append(Box((xb, h, zb), (xb + w2, h + h2, zb + d2), "cardboard", group, "box"))
    elif kind == "cylinder":
        r = min(_u(rng, 0.12, 0.35), avail / 2)
        h = _u(rng, 0.35, 1.2)
        parts.append(Cylinder(x0 + r + _u(rng, 0, avail - 2 * r), z + r, r, 0.0, h,
                              _pick(rng, ("plastic", "metal", "paint", "cardboard")), group))
    elif kind == "chair":
        w = min(_u(rng, 0.42, 0.55), avail)
        d = min(_u(rng, 0.42, 0.55), depth_max)
        seat, leg, back_h = _u(rng, 0.42, 0.5), _u(rng, 0.025, 0.045), _u(rng, 0.35, 0.5)
        xa = x0 + _u(rng, 0, avail - w)
        seat_mat = _pick(rng, ("fabric", "wood", "plastic"))
        frame_mat = _pick(rng, ("metal", "wood", "plastic"))
        for lx in (xa, xa + w - leg):
            for lz in (z, z + d - leg):
                parts.append(Box((lx, 0.0, lz), (lx + leg, seat, lz + leg), frame_mat, group, "chair"))
        parts.append(Box((xa, seat, z), (xa + w, seat + 0.05, z + d), seat_mat, group, "chair"))
        # the back rest on one of the four sides
        side = int(rng.integers(4))
        t = 0.04
        if side == 0:
            lo, hi = (xa, seat + 0.05, z), (xa + w, seat + back_h, z + t)
        elif side == 1:
            lo, hi = (xa, seat + 0.05, z + d - t), (xa + w, seat + back_h, z + d)
        elif side == 2:
            lo, hi = (xa, seat + 0.05, z), (xa + t, seat + back_h, z + d)
        else:
            lo, hi = (xa + w - t, seat + 0.05, z), (xa + w, seat + back_h, z + d)
        parts.append(Box(lo, hi, seat_mat, group, "chair"))
    elif kind == "table":
        w = min(_u(rng, 0.6, 1.2), avail)
        d = min(_u(rng, 0.6, 1.4), depth_max)
        h, top, leg = _u(rng, 0.68, 0.78), _u(rng, 0.025, 0.05), _u(rng, 0.04, 0.07)
        xa = x0 + _u(rng, 0, avail - w)
        top_mat = _pick(rng, ("wood", "plastic", "paint"))
        leg_mat = _pick(rng, ("metal", "wood"))
        for lx in (xa + 0.03, xa + w - leg - 0.03):
            for lz in (z + 0.03, z + d - leg - 0.03):
                parts.append(Box((lx, 0.0, lz), (lx + leg, h - top, lz + leg), leg_mat, group, "table"))
        parts.append(Box((xa, h - top, z), (xa + w, h, z + d), top_mat, group, "table"))
        if rng.random() < 0.5:  # something on the table
            bw, bd, bh = _u(rng, 0.15, 0.4), _u(rng, 0.15, 0.4), _u(rng, 0.05, 0.3)
            bx, bz = xa + _u(rng, 0, w - bw), z + _u(rng, 0, d - bd)
            parts.append(Box((bx, h, bz), (bx + bw, h + bh, bz + bd), _pick(rng, _OBJ_MATS), group, "table"))
    elif kind == "cabinet":
        w = min(_u(rng, 0.4, 0.6), avail)
        d = min(_u(rng, 0.5, 1.2), depth_max)
        h = min(_u(rng, 0.8, 2.0), height - 0.3)
        parts.append(Box((x0, 0.0, z), (x0 + w, h, z + d), _pick(rng, ("metal", "wood", "paint", "plastic")), group, "cabinet"))
    else:  # "board": a flat object (whiteboard, panel, mattress) standing against the wall
        t = _u(rng, 0.02, 0.06)
        d = min(_u(rng, 0.6, 1.6), depth_max)
        h = min(_u(rng, 0.8, 1.9), height - 0.3)
        parts.append(Box((x0, 0.0, z), (x0 + t, h, z + d), _pick(rng, ("paint", "wood", "plastic", "metal", "cardboard")), group, "board"))
    return parts


def _mirror_x(p: Box | Cylinder, width: float) -> Box | Cylinder:
    if isinstance(p, Cylinder):
        return Cylinder(width - p.x, p.z, p.radius, p.y0, p.y1, p.material, p.group, p.kind)
    return Box((width - p.hi[0], p.lo[1], p.lo[2]), (width - p.lo[0], p.hi[1], p.hi[2]), p.material, p.group, p.kind)


def footprint(p: Box | Cylinder) -> tuple[float, float, float, float]:
    """World ``(x0, z0, x1, z1)`` bounding the part's footprint (turned boxes included)."""
    if isinstance(p, Box) and p.yaw:
        c = p.corners()
        return float(c[:, 0].min()), float(c[:, 2].min()), float(c[:, 0].max()), float(c[:, 2].max())
    return p.lo[0], p.lo[2], p.hi[0], p.hi[2]


def _turn_group(parts: list[Box | Cylinder], yaw: float) -> list[Box | Cylinder]:
    """Turn an obstacle's parts by ``yaw`` about the centre of their joint footprint."""
    fps = [footprint(p) for p in parts]
    gx = (min(f[0] for f in fps) + max(f[2] for f in fps)) / 2
    gz = (min(f[1] for f in fps) + max(f[3] for f in fps)) / 2
    cs, sn = math.cos(yaw), math.sin(yaw)
    out: list[Box | Cylinder] = []
    for p in parts:
        if isinstance(p, Cylinder):
            x, z = p.x - gx, p.z - gz
            out.append(Cylinder(gx + cs * x + sn * z, gz - sn * x + cs * z, p.radius, p.y0, p.y1,
                                p.material, p.group, p.kind))
            continue
        cx, _, cz = p.centre
        x, z = cx - gx, cz - gz
        nx, nz = gx + cs * x + sn * z, gz - sn * x + cs * z
        hx, hz = (p.hi[0] - p.lo[0]) / 2, (p.hi[2] - p.lo[2]) / 2
        out.append(Box((nx - hx, p.lo[1], nz - hz), (nx + hx, p.hi[1], nz + hz), p.material,
                       p.group, p.kind, p.yaw + yaw))
    return out


def _maybe_turn(rng: np.random.Generator, parts: list[Box | Cylinder], kind: str,
                ok: Callable[[list[tuple[float, float, float, float]]], bool]) -> list[Box | Cylinder]:
    """Half the free-standing obstacles are turned by up to 40 degrees, if they still fit."""
    if kind in ("board", "cabinet") or rng.random() < 0.5:
        return parts
    turned = _turn_group(parts, math.radians(_u(rng, -40.0, 40.0)))
    return turned if ok([footprint(p) for p in turned]) else parts


def _overlaps(a: tuple[float, float, float, float], b: tuple[float, float, float, float],
              margin: float = 0.05) -> bool:
    return not (a[2] + margin <= b[0] or b[2] + margin <= a[0] or a[3] + margin <= b[1] or b[3] + margin <= a[1])


def _transpose_xz(p: Box | Cylinder) -> Box | Cylinder:
    """Swap the x and z axes of a part (to lay an along-z layout against a back/front wall)."""
    if isinstance(p, Cylinder):
        return Cylinder(p.z, p.x, p.radius, p.y0, p.y1, p.material, p.group, p.kind)
    return Box((p.lo[2], p.lo[1], p.lo[0]), (p.hi[2], p.hi[1], p.hi[0]), p.material, p.group, p.kind)


_KINDS = ("box", "cylinder", "chair", "table", "cabinet", "board")


def _wall_items(rng: np.random.Generator, side: str, length: float, height: float,
                blocked: list[tuple[float, float]]) -> list[WallItem]:
    items: list[WallItem] = []
    u = _u(rng, 0.3, 2.0)
    while u < length - 0.8:
        kind = "door" if rng.random() < 0.4 else "picture"
        if kind == "door":
            w, v0, v1 = _u(rng, 0.85, 1.1), 0.0, min(_u(rng, 2.0, 2.2), height - 0.1)
        else:
            w = _u(rng, 0.4, 1.2)
            v0 = _u(rng, 1.0, 1.5)
            v1 = min(v0 + _u(rng, 0.3, 0.9), height - 0.1)
        if u + w < length - 0.2 and all(u + w + 0.1 < a or u - 0.1 > b for a, b in blocked):
            items.append(WallItem(side, kind, u, u + w, v0, v1))
        u += w + _u(rng, 0.8, 5.0)
    return items


def _lights_row(rng: np.random.Generator, x: float, height: float, length: float, power: float,
                spacing: float) -> list[Light]:
    n = max(int(length // spacing), 1)
    start = (length - (n - 1) * spacing) / 2
    size = (0.3, 1.2) if rng.random() < 0.6 else (0.6, 0.6)
    return [Light(x, height, start + i * spacing, size, power) for i in range(n)]


def make_scene(seed: int, kind: str = "corridor", *, texel_density: float = 128.0,
               building: int | None = None) -> Scene:
    """A random corridor or room for ``seed`` (deterministic: ``numpy`` PCG64 only).

    Parameters
    ----------
    seed : int
        Any non-negative integer; the same seed gives the same scene on any machine.
    kind : {"corridor", "room"}
    texel_density : float
        Texture texels per metre (128 suits 640x480 frames; see ``generate.texel_density_for``).
    building : int, optional
        A building's seed: scenes of one building share their wall, floor and ceiling materials
        and colours (as the paper's nine videos were all shot in the corridors of one or two
        buildings) and their props (each obstacle material comes in a few looks, see
        ``render.N_PROPS``, as the paper's obstacle courses rearranged one lab's boxes and
        chairs), while ``seed`` still decides the layout, which obstacles stand where, their
        materials, the lighting level and the walk.  ``None`` (default): the scene has its own palette, and
        the scene is exactly what it was before this option existed.

    Raises
    ------
    ValueError
        For an unknown ``kind`` or a negative seed.
    """
    if kind not in SCENE_KINDS:
        raise ValueError(f"unknown scene kind {kind!r}; expected one of {list(SCENE_KINDS)}")
    if int(seed) < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    rng = np.random.Generator(np.random.PCG64([int(seed), 1 if kind == "corridor" else 2]))
    scene = _make_corridor(int(seed), rng) if kind == "corridor" else _make_room(int(seed), rng)
    scene.texel_density = float(texel_density)
    if building is not None:
        if int(building) < 0:
            raise ValueError(f"building must be >= 0, got {building}")
        brng = np.random.Generator(np.random.PCG64([int(building), 3]))
        scene.wall_material, scene.floor_material, scene.ceiling_material = _materials(brng)
        scene.palette_seed = int(building)
    return scene


def _materials(rng: np.random.Generator) -> tuple[str, str, str]:
    wall = _pick(rng, ("paint", "paint", "blocks", "wallpaper", "wall_tiles"))
    floor = _pick(rng, ("floor_tiles", "floor_tiles", "carpet", "wood", "linoleum"))
    ceiling = _pick(rng, ("acoustic", "acoustic", "paint"))
    return wall, floor, ceiling


def _light_level(rng: np.random.Generator) -> float:
    # about a third of the scenes are dim, like the paper's "Phillips corridor with dim lighting"
    return _u(rng, 0.4, 0.62) if rng.random() < 0.35 else _u(rng, 0.8, 1.05)


def _make_corridor(seed: int, rng: np.random.Generator) -> Scene:
    width, height, length = _u(rng, 2.4, 3.4), _u(rng, 2.5, 3.0), _u(rng, 26.0, 40.0)
    wall, floor, ceiling = _materials(rng)
    lane = 0.25
    clear = lane + 0.4
    xc = width / 2
    path = PathSpec(xc - lane, 1.6, xc + lane, length - 1.6, lane, speed=_u(rng, 0.6, 1.0),
                    height=_u(rng, 0.95, 1.25), clockwise=bool(rng.random() < 0.5))
    # recesses (doorways / alcoves) first; obstacles keep clear of them
    openings: list[Opening] = []
    for side in ("left", "right"):
        z = _u(rng, 3.0, 9.0)
        while z < length - 4.0:
            if rng.random() < 0.3:  # a side corridor (a T-junction), full height, dimmer inside
                w = _u(rng, 1.6, 2.6)
                openings.append(Opening(side, z, z + w, height, _u(rng, 4.0, 8.0)))
            else:  # a doorway or an alcove
                w = _u(rng, 0.9, 2.2)
                openings.append(Opening(side, z, z + w, min(_u(rng, 2.05, 2.4), height - 0.15), _u(rng, 0.6, 2.5)))
            z += w + _u(rng, 5.0, 15.0)
    obstacles: list[Box | Cylinder] = []
    footprints: list[tuple[float, float, float, float]] = []
    group = 0
    z = _u(rng, 2.0, 4.0)
    side_w = xc - clear
    while z < length - 2.5:
        side = "left" if rng.random() < 0.5 else "right"
        kind = _pick(rng, _KINDS, [0.25, 0.15, 0.18, 0.12, 0.12, 0.18])
        gap = _u(rng, 0.0, 0.15) if kind in ("cabinet", "board") else _u(rng, 0.0, max(side_w - 0.5, 0.0))
        parts = _object_parts(rng, kind, gap, side_w, z, 1.4, group, height)
        if side == "right":
            parts = [_mirror_x(p, width) for p in parts]
        parts = _maybe_turn(rng, parts, kind, lambda fps: all(
            fp[0] >= 0 and fp[2] <= width and (fp[2] <= xc - clear or fp[0] >= xc + clear) for fp in fps))
        fps = [footprint(p) for p in parts]
        blocked = any(o.side == side and not (fp[3] < o.z0 - 0.05 or fp[1] > o.z1 + 0.05)
                      for o in openings for fp in fps)
        if not blocked and not any(_overlaps(a, b) for a in fps for b in footprints):
            obstacles += parts
            footprints += fps
            group += 1
        z += _u(rng, 0.5, 3.0) + max(fp[3] for fp in fps) - z
    # an obstacle or two standing in front of the far walls
    for end in ("front", "back"):
        if rng.random() < 0.7:
            kind = _pick(rng, ("cabinet", "board", "box", "table"))
            parts = [_transpose_xz(p) for p in _object_parts(rng, kind, 0.0, 0.6, _u(rng, 0.1, width - 1.3), 1.2, group, height)]
            if end == "front":
                parts = [Box((p.lo[0], p.lo[1], length - p.hi[2]), (p.hi[0], p.hi[1], length - p.lo[2]), p.material, p.group, p.kind)
                         if isinstance(p, Box) else Cylinder(p.x, length - p.z, p.radius, p.y0, p.y1, p.material, p.group, p.kind)
                         for p in parts]
            obstacles += parts
            group += 1
    items: list[WallItem] = []
    for side in ("left", "right"):
        spans = [(o.z0, o.z1) for o in openings if o.side == side]
        items += _wall_items(rng, side, length, height, spans)
    for side in ("back", "front"):
        items += _wall_items(rng, side, width, height, [])
    spacing = _u(rng, 2.4, 4.0)
    lights = _lights_row(rng, xc, height, length, _u(rng, 6.0, 9.0), spacing)
    return Scene("corridor", width, height, length, wall, floor, ceiling, tuple(obstacles),
                 tuple(openings), tuple(items), tuple(lights), ambient=_u(rng, 0.35, 0.55),
                 light_level=_light_level(rng), path=path, seed=seed)


def _make_room(seed: int, rng: np.random.Generator) -> Scene:
    width, height, length = _u(rng, 5.0, 8.0), _u(rng, 2.6, 3.2), _u(rng, 6.0, 9.0)
    wall, floor, ceiling = _materials(rng)
    inset = _u(rng, 1.4, 1.8)
    radius = _u(rng, 0.6, 1.0)
    clear = 0.45
    path = PathSpec(inset, inset, width - inset, length - inset, radius, speed=_u(rng, 0.5, 0.85),
                    height=_u(rng, 0.95, 1.25), clockwise=bool(rng.random() < 0.5))
    openings: list[Opening] = []
    if rng.random() < 0.6:
        side = "left" if rng.random() < 0.5 else "right"
        z = _u(rng, 1.0, length - 2.5)
        openings.append(Opening(side, z, z + _u(rng, 0.9, 1.6), min(2.1, height - 0.2), _u(rng, 1.0, 3.0)))
    obstacles: list[Box | Cylinder] = []
    footprints: list[tuple[float, float, float, float]] = []
    group = 0
    band = inset - clear  # free depth between each wall and the camera's lane
    lane = (band, band, width - band, length - band)  # the lane's outer bound (x0, z0, x1, z1)
    # along the four walls: lay out against the left wall in (x, z), then rotate into place
    for side, wall_len in (("left", length), ("right", length), ("back", width), ("front", width)):
        z = _u(rng, 0.2, 1.2)
        while z < wall_len - 0.6:
            kind = _pick(rng, _KINDS, [0.22, 0.14, 0.2, 0.1, 0.17, 0.17])
            gap = _u(rng, 0.0, 0.15) if kind in ("cabinet", "board") else _u(rng, 0.0, max(band - 0.6, 0.0))
            parts = _object_parts(rng, kind, gap, band, z, min(1.4, wall_len - z - 0.2), group, height)
            if side == "right":
                parts = [_mirror_x(p, width) for p in parts]
            elif side in ("back", "front"):
                parts = [_transpose_xz(p) for p in parts]
                if side == "front":
                    parts = [_transpose_xz(_mirror_x(_transpose_xz(p), length)) for p in parts]
            parts = _maybe_turn(rng, parts, kind, lambda fps: all(
                fp[0] >= 0 and fp[1] >= 0 and fp[2] <= width and fp[3] <= length
                and not _overlaps(fp, lane, 0.0) for fp in fps))
            fps = [footprint(p) for p in parts]
            in_room = all(fp[0] >= 0 and fp[1] >= 0 and fp[2] <= width and fp[3] <= length for fp in fps)
            blocked = any(o.side == side and not (fp[3] < o.z0 - 0.05 or fp[1] > o.z1 + 0.05)
                          for o in openings for fp in fps)
            if in_room and not blocked and not any(_overlaps(a, b) for a in fps for b in footprints):
                obstacles += parts
                footprints += fps
                group += 1
            z += _u(rng, 0.3, 2.0) + max((fp[3] - fp[1]) if side in ("left", "right") else (fp[2] - fp[0]) for fp in fps)
    # the middle, inside the lane: a table with chairs, or a cluster of boxes
    ix0, ix1 = inset + clear, width - inset - clear
    iz0, iz1 = inset + clear, length - inset - clear
    if ix1 - ix0 > 0.5 and iz1 - iz0 > 0.5:
        for _ in range(int(rng.integers(1, 4))):
            kind = _pick(rng, ("table", "box", "cylinder", "chair"))
            z = _u(rng, iz0, max(iz1 - 0.7, iz0))
            parts = _object_parts(rng, kind, ix0, ix1, z, max(iz1 - z, 0.3), group, height)
            parts = _maybe_turn(rng, parts, kind, lambda fps: all(
                fp[0] >= ix0 and fp[1] >= iz0 and fp[2] <= ix1 and fp[3] <= iz1 for fp in fps))
            fps = [footprint(p) for p in parts]
            if all(fp[3] <= iz1 for fp in fps) and not any(_overlaps(a, b) for a in fps for b in footprints):
                obstacles += parts
                footprints += fps
                group += 1
    items: list[WallItem] = []
    for side, wall_len in (("left", length), ("right", length), ("back", width), ("front", width)):
        spans = [(o.z0, o.z1) for o in openings if o.side == side]
        items += _wall_items(rng, side, wall_len, height, spans)
    lights: list[Light] = []
    nx = 2 if width < 6.5 else 3
    power = _u(rng, 6.0, 9.0)
    for i in range(nx):
        x = width * (i + 0.5) / nx
        lights += _lights_row(rng, x, height, length, power, length / 2.2)
    return Scene("room", width, height, length, wall, floor, ceiling, tuple(obstacles),
                 tuple(openings), tuple(items), tuple(lights), ambient=_u(rng, 0.35, 0.55),
                 light_level=_light_level(rng), path=path, seed=seed)

