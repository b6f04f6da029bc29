"""Domain randomisation of the synthetic video (sim-to-real): a spec of ranges, sampled per video.

A :class:`Randomisation` holds the *ranges*; :func:`sample_look` draws one video's :class:`Look`
from them (seeded by the video's seed); :func:`randomise_scene` applies the look's geometric and
material part to a scene (real-home palettes, clutter, a window, the camera's height), and
:class:`CameraEffects` applies its photometric part to each rendered frame (exposure, gradient,
white balance, saturation, vignetting, defocus and motion blur, sensor noise, tone curve, JPEG).

Labels stay exact: the mask comes from the geometry (the renderer's ray cast), and the
photometric effects only ever touch the RGB frame.  Without a randomisation nothing here runs and
the generator's frames are byte for byte what they were before this module existed.

Streams: the look of a video from ``PCG64([seed, 4242])``, its clutter from ``[seed, 4244]``, its
window from ``[seed, 4245]``, its noise bank from ``[seed, 4246, w, h]``, its furniture materials
and colours from ``[seed, 4247]``, its home furniture from ``[seed, 4249]`` and each frame's draws
(flicker, motion blur, noise offsets, JPEG quality) from ``[seed, 4243, frame_index + 1]``.

Why one module of ~860 lines: the spec, the look drawn from it and the three places it acts
(materials and furniture, clutter, camera effects) share one vocabulary of ranges and draws;
split up, each part would import the spec and the look back and the stream numbers would be
spread over several files.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import cv2
import numpy as np

from monoobs.synth.scene import Box, Cylinder, Scene, WallItem, footprint

Range = tuple[float, float]


@dataclass(frozen=True)
class Randomisation:
    """Ranges of the domain randomisation; each ``(lo, hi)`` is drawn uniformly once per video.

    Parameters
    ----------
    home_palette : float
        Probability that a video gets a real-home palette: walls painted white, off-white,
        beige, greige or light grey, a white ceiling, a wood, carpet or tiled floor, and
        furniture mostly in wood and fabric.  Otherwise the scene keeps its own materials.
    clutter : (lo, hi)
        Small props (0.06-0.5 m: boxes, bins, bags, books, lamps) per metre of wall, placed
        against the walls, next to furniture and on top of it (partial occlusion).
    furniture : (lo, hi)
        Home furniture pieces per room video (``floor(U(lo, hi))``, in home-palette rooms only):
        sofas, armchairs, beds, bookcases with books, dressers with a television, each against
        a wall in place of the obstacles that stood there.
    window : float
        Probability of a window (a bright patch 0.8-2 m wide, labelled wall) on one wall.
    exposure : (lo, hi) or None
        Auto-exposure: the target mean grey level of a frame.  Each frame's gain is
        ``(target / mean) ** 0.8`` of its clean render's mean (a camera that mostly, not fully,
        compensates); ``None``: no auto-exposure (the renderer's exposure).
    gain : (lo, hi)
        Exposure error on top of the auto-exposure (1 = none).
    contrast : (lo, hi)
        Contrast about the frame's target mean grey level (1 = unchanged; real frames have
        darker darks and brighter brights than the renderer's soft light).
    flicker : float
        Per-frame auto-exposure drift: the gain is multiplied by ``exp(N(0, flicker))``.
    gradient : (lo, hi)
        Amplitude of a linear brightness gradient across the frame (random direction).
    vignette : (lo, hi)
        Darkening in the frame's corners (0.28 in the unrandomised renderer).
    white_balance : (lo, hi)
        Colour temperature as a log gain: red ``exp(+t)``, blue ``exp(-t)`` (warm > 0).
    tint : (lo, hi)
        Green-magenta cast as a log gain of green.
    saturation : (lo, hi)
        Colour saturation factor (1 = unchanged).
    gamma : (lo, hi)
        Tone curve exponent applied as ``255 (x / 255) ** (1 / gamma)``.
    read_noise : (lo, hi)
        Sensor read noise, standard deviation in grey levels.
    shot_noise : (lo, hi)
        Signal-dependent noise: the standard deviation is ``sqrt(read^2 + shot^2 * I)``.
    defocus : (lo, hi)
        Gaussian blur sigma in pixels (at least 0.3; the plain renderer's is 0.65).
    motion_blur : (lo, hi)
        Longest motion streak of the video in pixels; each frame draws its streak length
        ``U(0, max)`` (half of the frames have none) and direction.
    jpeg : (lo, hi)
        JPEG quality of the video (each frame +-5); ``(0, 0)`` turns JPEG off.
    camera_height : (lo, hi) or None
        Camera height above the floor in metres (``None``: the scene's own, 0.95-1.25 m).
    pitch_deg : (lo, hi) or None
        The camera's fixed pitch in degrees (negative: looking down), before its wobble
        (``None``: the walk's own, -5..+2 degrees).
    """

    home_palette: float = 0.75
    clutter: Range = (0.5, 2.0)
    furniture: Range = (0.0, 3.99)
    window: float = 0.5
    exposure: Range | None = (95.0, 150.0)
    gain: Range = (0.8, 1.25)
    contrast: Range = (1.1, 1.9)
    flicker: float = 0.03
    gradient: Range = (0.0, 0.45)
    vignette: Range = (0.1, 0.5)
    white_balance: Range = (-0.12, 0.08)
    tint: Range = (-0.04, 0.04)
    saturation: Range = (0.7, 1.15)
    gamma: Range = (0.85, 1.2)
    read_noise: Range = (0.8, 4.0)
    shot_noise: Range = (0.0, 0.35)
    defocus: Range = (0.3, 0.9)
    motion_blur: Range = (0.0, 4.0)
    jpeg: Range = (35.0, 95.0)
    camera_height: Range | None = (0.6, 1.5)
    pitch_deg: Range | None = (-15.0, 5.0)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            lo_b, hi_b = LIMITS[f.name]
            if v is None and f.name in OPTIONAL:
                continue
            if isinstance(v, (tuple, list)):
                if len(v) != 2:
                    raise ValueError(f"randomisation {f.name} must be a (lo, hi) pair, got {v!r}")
                lo, hi = (float(x) for x in v)
                if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
                    raise ValueError(f"randomisation {f.name}: need lo <= hi, got {lo:g}:{hi:g}")
                if lo < lo_b or hi > hi_b:
                    raise ValueError(f"randomisation {f.name} {lo:g}:{hi:g} out of range "
                                     f"{lo_b:g}..{hi_b:g}")
                if f.name == "jpeg" and lo < 1 and hi > 0:
                    raise ValueError("randomisation jpeg: quality must be 1..100, or 0:0 for none")
                object.__setattr__(self, f.name, (lo, hi))
            else:
                p = float(v)
                if not lo_b <= p <= hi_b:
                    raise ValueError(f"randomisation {f.name} {p:g} out of range {lo_b:g}..{hi_b:g}")
                object.__setattr__(self, f.name, p)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ranges as ``[lo, hi]`` lists."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Randomisation:
        """Inverse of :meth:`to_dict` (``ValueError`` for an unknown key or a bad value)."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown randomisation parameter {unknown[0]!r}; expected one of "
                             f"{', '.join(sorted(names))}")
        return cls(**d)

    def with_overrides(self, **kw: Any) -> Randomisation:
        """A copy with some ranges replaced (``ValueError`` for an unknown name or bad value)."""
        names = {f.name for f in fields(self)}
        for k in kw:
            if k not in names:
                raise ValueError(f"unknown randomisation parameter {k!r}; expected one of "
                                 f"{', '.join(sorted(names))}")
        return replace(self, **kw)


#: hard bounds of every parameter (a range must lie inside them)
LIMITS: dict[str, Range] = {
    "home_palette": (0.0, 1.0), "clutter": (0.0, 6.0), "furniture": (0.0, 8.0), "window": (0.0, 1.0),
    "exposure": (20.0, 230.0), "contrast": (0.5, 3.0), "gain": (0.2, 4.0), "flicker": (0.0, 0.3), "gradient": (0.0, 0.9), "vignette": (0.0, 0.8),
    "white_balance": (-0.6, 0.6), "tint": (-0.3, 0.3), "saturation": (0.0, 2.5),
    "gamma": (0.4, 2.5), "read_noise": (0.0, 20.0), "shot_noise": (0.0, 2.0),
    "defocus": (0.0, 6.0), "motion_blur": (0.0, 30.0), "jpeg": (0.0, 100.0),
    "camera_height": (0.3, 2.0), "pitch_deg": (-35.0, 25.0),
}

#: parameters that may be ``None`` (left as the scene and the renderer have them)
OPTIONAL = ("camera_height", "pitch_deg", "exposure")

_PHOTO_OFF = dict(exposure=None, contrast=(1.0, 1.0), gain=(1.0, 1.0), flicker=0.0, gradient=(0.0, 0.0), vignette=(0.28, 0.28),
                  white_balance=(0.0, 0.0), tint=(0.0, 0.0), saturation=(1.0, 1.0),
                  gamma=(1.0, 1.0), read_noise=(1.8, 1.8), shot_noise=(0.0, 0.0),
                  defocus=(0.65, 0.65), motion_blur=(0.0, 0.0), jpeg=(0.0, 0.0))

#: named presets: ``home`` is the documented default of ``monoobs synth --randomise``
PRESETS: dict[str, Randomisation] = {
    "home": Randomisation(),
    # the photometric effects only: the same geometry and masks as without randomisation
    "photometric": Randomisation(home_palette=0.0, clutter=(0.0, 0.0), furniture=(0.0, 0.0), window=0.0,
                                 camera_height=None, pitch_deg=None),
    # the geometry and materials only: the camera effects stay as the renderer's
    "geometry": Randomisation(**_PHOTO_OFF),  # type: ignore[arg-type]
    "strong": Randomisation(home_palette=0.85, clutter=(0.8, 3.0), furniture=(1.0, 5.99), window=0.7, exposure=(60.0, 170.0),
                            gain=(0.6, 1.6), contrast=(0.9, 2.1),
                            flicker=0.06, gradient=(0.0, 0.55), vignette=(0.1, 0.6),
                            white_balance=(-0.2, 0.3), tint=(-0.06, 0.06), saturation=(0.7, 1.6),
                            gamma=(0.75, 1.35), read_noise=(1.0, 7.0), shot_noise=(0.0, 0.6),
                            defocus=(0.5, 2.2), motion_blur=(0.0, 10.0), jpeg=(20.0, 90.0),
                            camera_height=(0.4, 1.6), pitch_deg=(-22.0, 8.0)),
}
DEFAULT_PRESET = "home"
#: parameters that leave the geometry (and so the masks) alone
PHOTOMETRIC = frozenset(_PHOTO_OFF)


@dataclass(frozen=True)
class Look:
    """One video's draw from a :class:`Randomisation` (see there for the meaning of each value).

    ``camera_height`` and ``pitch_deg`` are ``None`` when the spec leaves the camera alone
    (the ``photometric`` preset), ``jpeg`` is 0 for no JPEG.
    """

    home_palette: bool
    wall_rgb: tuple[float, float, float]
    floor_material: str
    floor_rgb: tuple[float, float, float]
    ceiling_rgb: tuple[float, float, float]
    clutter: float
    furniture: int
    window: bool
    exposure: float | None
    gain: float
    contrast: float
    flicker: float
    gradient: float
    gradient_angle: float
    vignette: float
    white_balance: float
    tint: float
    saturation: float
    gamma: float
    read_noise: float
    shot_noise: float
    defocus: float
    motion_blur: float
    jpeg: int
    camera_height: float | None
    pitch_deg: float | None

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


#: real-home wall paints (albedo RGB): white, off-white, cream, beige, greige, light and mid
#: grey, pale blue-grey, pale sage, pale yellow
HOME_WALLS = ((0.86, 0.85, 0.82), (0.83, 0.81, 0.75), (0.84, 0.79, 0.66), (0.78, 0.70, 0.58),
              (0.70, 0.66, 0.60), (0.72, 0.72, 0.71), (0.58, 0.58, 0.57), (0.66, 0.70, 0.74),
              (0.68, 0.73, 0.64), (0.85, 0.80, 0.62))
#: floors of homes and offices: (material, probability, tints); ``None``: the material's own colour
HOME_FLOORS: tuple[tuple[str, float, tuple[tuple[float, float, float], ...] | None], ...] = (
    ("wood", 0.45, None),
    ("carpet", 0.3, ((0.55, 0.50, 0.44), (0.45, 0.45, 0.45), (0.40, 0.34, 0.28),
                     (0.38, 0.42, 0.48), (0.62, 0.58, 0.50))),
    ("floor_tiles", 0.25, ((0.80, 0.76, 0.68), (0.62, 0.62, 0.62), (0.66, 0.46, 0.34),
                           (0.72, 0.70, 0.64))),
)
#: furniture materials in a home: (material, probability)
HOME_OBJECTS: tuple[tuple[str, float], ...] = (("wood", 0.34), ("fabric", 0.28), ("plastic", 0.1), ("paint", 0.1),
                ("cardboard", 0.1), ("metal", 0.08))

#: colours of painted, plastic and upholstered furniture in a home: white, cream, beige, grey,
#: dark grey, black, brown, navy, dark red, olive (wood, metal and cardboard keep their own)
HOME_FURNITURE = ((0.85, 0.84, 0.80), (0.85, 0.80, 0.68), (0.72, 0.64, 0.52), (0.50, 0.50, 0.50),
                  (0.25, 0.25, 0.26), (0.10, 0.10, 0.10), (0.38, 0.27, 0.18), (0.15, 0.20, 0.35),
                  (0.45, 0.15, 0.13), (0.40, 0.40, 0.25))
_TINTED = ("paint", "plastic", "fabric")


def _u(rng: np.random.Generator, r: Range) -> float:
    return float(r[0] + (r[1] - r[0]) * rng.random())


def _jitter(rng: np.random.Generator, rgb: tuple[float, float, float], amount: float = 0.04
            ) -> tuple[float, float, float]:
    k = 1.0 + amount * (2 * rng.random() - 1)
    c = [min(max(v * k * (1.0 + 0.5 * amount * (2 * rng.random() - 1)), 0.05), 0.95) for v in rgb]
    return (round(c[0], 5), round(c[1], 5), round(c[2], 5))


def sample_look(spec: Randomisation, seed: int) -> Look:
    """Draw one video's look from ``spec`` (the same ``seed`` gives the same look).

    Parameters
    ----------
    spec : Randomisation
    seed : int
        The video's seed (>= 0).

    Returns
    -------
    Look
    """
    rng = np.random.Generator(np.random.PCG64([int(seed), 4242]))
    # every draw is made whatever the spec, so one range never shifts another's stream
    home = bool(rng.random() < spec.home_palette)
    wall = _jitter(rng, HOME_WALLS[int(rng.integers(len(HOME_WALLS)))])
    r = rng.random()
    acc = 0.0
    floor_mat, tints = HOME_FLOORS[-1][0], HOME_FLOORS[-1][2]
    for mat, p, t in HOME_FLOORS:
        acc += p
        if r < acc:
            floor_mat, tints = mat, t
            break
    k = int(rng.integers(8))
    floor = _jitter(rng, tints[k % len(tints)], 0.08) if tints else (0.0, 0.0, 0.0)
    ceiling = _jitter(rng, (0.88, 0.87, 0.85), 0.03)
    clutter = _u(rng, spec.clutter)
    window = bool(rng.random() < spec.window)
    vals = {name: _u(rng, getattr(spec, name)) for name in (
        "gain", "contrast", "gradient", "vignette", "white_balance", "tint", "saturation", "gamma",
        "read_noise", "shot_noise", "defocus", "motion_blur", "jpeg")}
    angle = float(2 * math.pi * rng.random())
    jpeg = int(round(vals.pop("jpeg")))
    height = _u(rng, spec.camera_height or (0.0, 0.0))
    pitch = _u(rng, spec.pitch_deg or (0.0, 0.0))
    exposure = _u(rng, spec.exposure or (0.0, 0.0))
    furniture = int(math.floor(_u(rng, spec.furniture)))
    return Look(home_palette=home, wall_rgb=wall, floor_material=floor_mat, floor_rgb=floor,
                ceiling_rgb=ceiling, clutter=clutter, furniture=furniture, window=window, flicker=spec.flicker,
                gradient_angle=angle, jpeg=jpeg,
                camera_height=None if spec.camera_height is None else height,
                pitch_deg=None if spec.pitch_deg is None else pitch,
                exposure=None if spec.exposure is None else exposure, **vals)


# -- geometry and materials --------------------------------------------------------------------
def randomise_scene(scene: Scene, look: Look, seed: int, *, keep_palette: bool = False) -> Scene:
    """The scene with ``look``'s materials, clutter, window and camera height applied.

    Parameters
    ----------
    scene : Scene
        As :func:`~monoobs.synth.scene.make_scene` built it (not modified).
    look : Look
    seed : int
        The video's seed (the clutter's and the window's streams).
    keep_palette : bool
        Keep the scene's wall / floor / ceiling materials (a building's shared palette).

    Returns
    -------
    Scene
        A new scene; everything the look does not touch is the input's.
    """
    out = replace(scene, _cache={})
    if look.home_palette and not keep_palette:
        out.wall_material = "paint"
        out.ceiling_material = "paint"
        out.floor_material = look.floor_material
        out.tints = {"wall": look.wall_rgb, "ceiling": look.ceiling_rgb}
        if any(look.floor_rgb):
            out.tints["floor"] = look.floor_rgb
    obstacles = list(scene.obstacles)
    if look.home_palette:
        mrng = np.random.Generator(np.random.PCG64([int(seed), 4247]))
        mats, probs = zip(*HOME_OBJECTS, strict=True)
        remap: dict[tuple[int, str], str] = {}
        tints = dict(out.tints or {})
        for i, p in enumerate(obstacles):
            key = (p.group, p.material)
            if key not in remap:
                remap[key] = str(mats[int(mrng.choice(len(mats), p=probs))])
                colour = _jitter(mrng, HOME_FURNITURE[int(mrng.integers(len(HOME_FURNITURE)))], 0.06)
                if remap[key] in _TINTED:
                    tints[f"object {p.group} {remap[key]}"] = colour
            obstacles[i] = replace(p, material=remap[key])
        if scene.kind == "room" and look.furniture > 0:
            frng = np.random.Generator(np.random.PCG64([int(seed), 4249]))
            obstacles = home_furniture(out, look.furniture, frng, obstacles, tints)
        out.tints = tints or None
    obstacles += clutter_props(out, look.clutter, np.random.Generator(np.random.PCG64([int(seed), 4244])),
                               first_group=1 + max((p.group for p in obstacles), default=-1),
                               existing=obstacles)
    out.obstacles = tuple(obstacles)
    if look.window:
        win = _window(out, np.random.Generator(np.random.PCG64([int(seed), 4245])))
        if win is not None:
            out.wall_items = (*out.wall_items, win)
    if look.camera_height is not None and out.path is not None:
        out.path = replace(out.path, height=min(look.camera_height, out.height - 0.3))
    return out


def _free_band(scene: Scene) -> list[tuple[str, float, float]]:
    """Per side, the depth from the wall that props may use: ``(side, along_len, depth)``."""
    assert scene.path is not None
    p = scene.path
    if scene.kind == "corridor":
        # the lane is |x - centre| < lane + 0.4 (camera.py keeps 0.4 m to any obstacle)
        d = max((p.x0 - 0.4) - 0.05, 0.0)
        return [("left", scene.length, d), ("right", scene.length, d)]
    d = max(min(p.x0, p.z0) - 0.45 - 0.05, 0.0)
    return [("left", scene.length, d), ("right", scene.length, d),
            ("back", scene.width, d), ("front", scene.width, d)]


def _place(side: str, a: float, b: float, w: float, d: float, scene: Scene
           ) -> tuple[float, float, float, float]:
    """Footprint ``(x0, z0, x1, z1)`` of a prop ``a..a+w`` along ``side`` at ``b..b+d`` from it."""
    if side == "left":
        return b, a, b + d, a + w
    if side == "right":
        return scene.width - b - d, a, scene.width - b, a + w
    if side == "back":
        return a, b, a + w, b + d
    return a, scene.length - b - d, a + w, scene.length - b


def _sub(side: str, fp: tuple[float, float, float, float], a0: float, a1: float, b0: float,
         b1: float) -> tuple[float, float, float, float]:
    """The part of a wall-standing footprint at ``a0..a1`` along the wall and ``b0..b1`` from it."""
    x0, z0, x1, z1 = fp
    if side == "left":
        return x0 + b0, z0 + a0, x0 + b1, z0 + a1
    if side == "right":
        return x1 - b1, z0 + a0, x1 - b0, z0 + a1
    if side == "back":
        return x0 + a0, z0 + b0, x0 + a1, z0 + b1
    return x0 + a0, z1 - b1, x0 + a1, z1 - b0


#: home furniture: (kind, probability, (length along the wall), (depth from it))
FURNITURE = (("sofa", 0.28, (1.5, 2.2), (0.8, 0.95)), ("armchair", 0.14, (0.75, 0.95), (0.75, 0.9)),
             ("bed", 0.2, (1.9, 2.1), (0.9, 1.4)), ("bookcase", 0.2, (0.6, 1.2), (0.28, 0.4)),
             ("dresser", 0.18, (0.8, 1.5), (0.4, 0.55)))


def _piece(rng: np.random.Generator, kind: str, side: str, fp: tuple[float, float, float, float],
           group: int, height: float, tints: dict[str, tuple[float, float, float]]) -> list[Box | Cylinder]:
    """The boxes of one furniture piece on ``fp`` with its back to the ``side`` wall."""
    x0, z0, x1, z1 = fp
    length = (z1 - z0) if side in ("left", "right") else (x1 - x0)
    depth = (x1 - x0) if side in ("left", "right") else (z1 - z0)

    def box(a0: float, a1: float, b0: float, b1: float, y0: float, y1: float, mat: str) -> Box:
        lo_x, lo_z, hi_x, hi_z = _sub(side, fp, a0, a1, b0, b1)
        return Box((lo_x, y0, lo_z), (hi_x, y1, hi_z), mat, group, kind)

    def tint(mat: str, palette: tuple[tuple[float, float, float], ...] = HOME_FURNITURE) -> None:
        tints[f"object {group} {mat}"] = _jitter(rng, palette[int(rng.integers(len(palette)))], 0.06)

    parts: list[Box | Cylinder] = []
    if kind in ("sofa", "armchair"):
        seat, arm, back_t = 0.38 + 0.08 * rng.random(), 0.12 + 0.1 * rng.random(), 0.18 + 0.08 * rng.random()
        back_h, arm_h = 0.75 + 0.2 * rng.random(), seat + 0.15 + 0.1 * rng.random()
        parts += [box(arm, length - arm, back_t, depth, 0.0, seat, "fabric"),
                  box(0.0, length, 0.0, back_t, 0.0, back_h, "fabric"),
                  box(0.0, arm, back_t, depth, 0.0, arm_h, "fabric"),
                  box(length - arm, length, back_t, depth, 0.0, arm_h, "fabric")]
        n = max(int(round((length - 2 * arm) / 0.55)), 1)  # seat cushions, slightly apart
        cw = (length - 2 * arm) / n
        for k in range(n):
            parts.append(box(arm + k * cw + 0.01, arm + (k + 1) * cw - 0.01, back_t + 0.02, depth - 0.01,
                             seat, seat + 0.1, "fabric"))
        tint("fabric")
    elif kind == "bed":
        base_h, top = 0.25 + 0.1 * rng.random(), 0.5 + 0.1 * rng.random()
        head = rng.random() < 0.5  # the headboard at one end
        a_h = (0.0, 0.06) if head else (length - 0.06, length)
        parts += [box(0.0, length, 0.0, depth, 0.0, base_h, "wood"),
                  box(0.06 if head else 0.0, length if head else length - 0.06, 0.0, depth, base_h, top, "fabric"),
                  box(*a_h, 0.0, depth, 0.0, top + 0.35 + 0.4 * rng.random(), "wood")]
        pa = (0.1, 0.5) if head else (length - 0.5, length - 0.1)
        parts.append(box(*pa, 0.1, depth - 0.1, top, top + 0.12, "paint"))  # the pillow(s)
        tint("fabric")
        tint("paint", HOME_FURNITURE[:2])
    elif kind == "bookcase":
        h = min(1.4 + 0.7 * rng.random(), height - 0.3)
        t = 0.02
        parts += [box(0.0, length, 0.0, t, 0.0, h, "wood"), box(0.0, t, 0.0, depth, 0.0, h, "wood"),
                  box(length - t, length, 0.0, depth, 0.0, h, "wood")]
        n = 3 + int(rng.integers(3))
        gap = (h - t) / n
        for k in range(n + 1):
            parts.append(box(t, length - t, t, depth, k * gap, k * gap + t, "wood"))
        for k in range(n):
            a = t + 0.01
            while a < length - t - 0.12:  # rows of books of one height, some gaps
                w = 0.08 + 0.3 * rng.random()
                bh = min(gap * (0.55 + 0.4 * rng.random()), gap - 0.02)
                if rng.random() < 0.8 and a + w < length - t:
                    mat = ("paint", "plastic", "cardboard")[int(rng.integers(3))]
                    parts.append(box(a, a + w, t + 0.02, depth - 0.03 * rng.random() - 0.01,
                                     k * gap + t, k * gap + t + bh, mat))
                a += w + 0.02 + 0.1 * rng.random()
        tint("paint", ((0.55, 0.12, 0.10), (0.12, 0.22, 0.45), (0.80, 0.78, 0.70), (0.20, 0.35, 0.20)))
        tint("plastic", ((0.10, 0.10, 0.10), (0.70, 0.55, 0.20), (0.45, 0.45, 0.50)))
    else:  # dresser (or a TV stand) with a television on it, or a lamp
        h = 0.6 + 0.35 * rng.random()
        parts.append(box(0.0, length, 0.0, depth, 0.0, h, "wood"))
        if rng.random() < 0.6:
            tw = min(0.6 + 0.5 * rng.random(), length - 0.1)
            a0 = (length - tw) / 2
            th = 0.56 * tw
            parts += [box(a0 + tw / 2 - 0.12, a0 + tw / 2 + 0.12, 0.08, 0.25, h, h + 0.03, "plastic"),
                      box(a0 + tw / 2 - 0.03, a0 + tw / 2 + 0.03, 0.12, 0.16, h + 0.03, h + 0.1, "plastic"),
                      box(a0, a0 + tw, 0.1, 0.16, h + 0.1, h + 0.1 + th, "plastic")]
            tints[f"object {group} plastic"] = _jitter(rng, (0.06, 0.06, 0.07), 0.05)
        else:
            cx, cz, _, _ = _sub(side, fp, length * 0.75, length * 0.75, depth / 2, depth / 2)
            parts += [Cylinder(cx, cz, 0.07, h, h + 0.3, "paint", group, kind),
                      Cylinder(cx, cz, 0.16, h + 0.3, h + 0.55, "fabric", group, kind)]
            tint("paint")
            tint("fabric", HOME_FURNITURE[:3])
    return parts


def home_furniture(scene: Scene, n: int, rng: np.random.Generator, obstacles: list[Box | Cylinder],
                   tints: dict[str, tuple[float, float, float]]) -> list[Box | Cylinder]:
    """``n`` furniture pieces against a room's walls, in place of the obstacles standing there.

    Each piece takes a random place along a random wall, within the free band between the wall
    and the camera's lap, away from the doorways; obstacle groups whose footprint it would
    touch are removed.  A piece that does not fit (too deep for the band) is skipped.

    Parameters
    ----------
    scene : Scene
        A room (its path and openings decide the free band).
    n : int
        Pieces to try.
    rng : numpy.random.Generator
    obstacles : list
        The room's obstacle parts (not modified).
    tints : dict
        The scene's tints; the pieces' colours are added to it.

    Returns
    -------
    list of Box and Cylinder
        The obstacles with the pieces in.
    """
    out = list(obstacles)
    group = 1 + max((p.group for p in out), default=-1)
    bands = _free_band(scene)
    kinds, probs = [f[0] for f in FURNITURE], [f[1] for f in FURNITURE]
    for _ in range(n):
        kind_i = int(rng.choice(len(kinds), p=probs))
        side, along, band = bands[int(rng.integers(len(bands)))]
        _, _, (l0, l1), (d0, d1) = FURNITURE[kind_i]
        length, depth = l0 + (l1 - l0) * rng.random(), d0 + (d1 - d0) * rng.random()
        depth = min(depth, band)
        if depth < d0 or length > along - 0.4:
            continue
        a = 0.2 + (along - 0.4 - length) * rng.random()
        fp = _place(side, a, 0.0, length, depth, scene)
        if any(o.side == side and not (fp[3] < o.z0 - 0.05 or fp[1] > o.z1 + 0.05)
               for o in scene.openings):
            continue
        gone = {p.group for p in out if _overlap(footprint(p), fp, 0.03)}
        out = [p for p in out if p.group not in gone]
        out += _piece(rng, kinds[kind_i], side, fp, group, scene.height, tints)
        group += 1
    # in the middle of the lap (where the camera's glances mostly go): a sofa or an armchair
    # turned any way, or a dining table with chairs
    assert scene.path is not None
    p = scene.path
    mx0, mz0, mx1, mz1 = p.x0 + 0.55, p.z0 + 0.55, p.x1 - 0.55, p.z1 - 0.55
    for _ in range(n // 2):
        if rng.random() < 0.5:
            kind = "sofa" if rng.random() < 0.6 else "armchair"
            _, _, (l0, l1), (d0, d1) = FURNITURE[kinds.index(kind)]
            length, depth = l0 + (l1 - l0) * rng.random(), d0 + (d1 - d0) * rng.random()
            side = SIDES_ALL[int(rng.integers(4))]  # where its back is
            w, d = (depth, length) if side in ("left", "right") else (length, depth)
            if w > mx1 - mx0 or d > mz1 - mz0:
                continue
            x0, z0 = mx0 + (mx1 - mx0 - w) * rng.random(), mz0 + (mz1 - mz0 - d) * rng.random()
            fp = (x0, z0, x0 + w, z0 + d)
            parts = _piece(rng, kind, side, fp, group, scene.height, tints)
        else:
            w, d = 0.8 + 0.8 * rng.random(), 0.8 + 0.6 * rng.random()
            if w + 1.0 > mx1 - mx0 or d + 1.0 > mz1 - mz0:
                continue
            x0 = mx0 + 0.5 + (mx1 - mx0 - w - 1.0) * rng.random()
            z0 = mz0 + 0.5 + (mz1 - mz0 - d - 1.0) * rng.random()
            fp = (x0 - 0.5, z0 - 0.5, x0 + w + 0.5, z0 + d + 0.5)
            parts = _dining(rng, (x0, z0, x0 + w, z0 + d), group, tints)
        gone = {q.group for q in out if _overlap(footprint(q), fp, 0.03)}
        out = [q for q in out if q.group not in gone]
        out += parts
        group += 1
    return out


SIDES_ALL = ("left", "right", "back", "front")


def _dining(rng: np.random.Generator, top: tuple[float, float, float, float], group: int,
            tints: dict[str, tuple[float, float, float]]) -> list[Box | Cylinder]:
    """A dining table on ``top`` (its footprint) with two to four chairs pulled up to it."""
    x0, z0, x1, z1 = top
    h, leg = 0.72 + 0.05 * rng.random(), 0.05
    parts: list[Box | Cylinder] = [Box((x0, h - 0.04, z0), (x1, h, z1), "wood", group, "dining")]
    for lx in (x0 + 0.04, x1 - 0.04 - leg):
        for lz in (z0 + 0.04, z1 - 0.04 - leg):
            parts.append(Box((lx, 0.0, lz), (lx + leg, h - 0.04, lz + leg), "wood", group, "dining"))
    mat = "fabric" if rng.random() < 0.5 else "paint"
    tints[f"object {group} {mat}"] = _jitter(rng, HOME_FURNITURE[int(rng.integers(len(HOME_FURNITURE)))], 0.06)
    cw, seat = 0.44, 0.45
    spots = [("back", (x0 + x1) / 2), ("front", (x0 + x1) / 2), ("left", (z0 + z1) / 2), ("right", (z0 + z1) / 2)]
    for side, c in spots[: 2 + int(rng.integers(3))]:
        # the chair's footprint beside the table's edge, its back rest away from the table
        if side == "back":
            fx0, fz0 = c - cw / 2, z0 - cw + 0.12
        elif side == "front":
            fx0, fz0 = c - cw / 2, z1 - 0.12
        elif side == "left":
            fx0, fz0 = x0 - cw + 0.12, c - cw / 2
        else:
            fx0, fz0 = x1 - 0.12, c - cw / 2
        fx1, fz1 = fx0 + cw, fz0 + cw
        for lx in (fx0, fx1 - 0.03):
            for lz in (fz0, fz1 - 0.03):
                parts.append(Box((lx, 0.0, lz), (lx + 0.03, seat, lz + 0.03), "wood", group, "dining"))
        parts.append(Box((fx0, seat, fz0), (fx1, seat + 0.05, fz1), mat, group, "dining"))
        lo, hi = {"back": ((fx0, fz0), (fx1, fz0 + 0.04)), "front": ((fx0, fz1 - 0.04), (fx1, fz1)),
                  "left": ((fx0, fz0), (fx0 + 0.04, fz1)), "right": ((fx1 - 0.04, fz0), (fx1, fz1))}[side]
        parts.append(Box((lo[0], seat + 0.05, lo[1]), (hi[0], seat + 0.5, hi[1]), mat, group, "dining"))
    return parts


def _small_parts(rng: np.random.Generator, fp: tuple[float, float, float, float], y0: float,
                 group: int) -> list[Box | Cylinder]:
    """A small prop on the footprint ``fp`` standing at height ``y0``."""
    x0, z0, x1, z1 = fp
    w, d = x1 - x0, z1 - z0
    kind = rng.random()
    mat = str(("cardboard", "plastic", "fabric", "wood", "paint", "metal")[int(rng.integers(6))])
    if kind < 0.35:  # a box, a bag, a pile of books
        h = 0.06 + 0.4 * rng.random() ** 1.5
        parts: list[Box | Cylinder] = [Box((x0, y0, z0), (x1, y0 + h, z1), mat, group, "prop")]
        if rng.random() < 0.3:
            h2 = 0.04 + 0.15 * rng.random()
            parts.append(Box((x0 + 0.1 * w, y0 + h, z0 + 0.1 * d), (x1 - 0.15 * w, y0 + h + h2, z1 - 0.1 * d),
                             "cardboard", group, "prop"))
        return parts
    if kind < 0.65:  # a bin, a vase, a bucket, a bottle
        r = 0.5 * min(w, d)
        h = min(0.1 + 0.55 * rng.random(), 5 * r + 0.1)
        return [Cylinder((x0 + x1) / 2, (z0 + z1) / 2, r, y0, y0 + h, mat, group, "prop")]
    if kind < 0.8:  # a lamp: a thin stand and a shade
        r = 0.5 * min(w, d)
        h = 0.3 + 1.2 * rng.random() if y0 == 0 else 0.2 + 0.3 * rng.random()
        cx, cz = (x0 + x1) / 2, (z0 + z1) / 2
        return [Cylinder(cx, cz, min(0.02, r), y0, y0 + h, "metal", group, "prop"),
                Cylinder(cx, cz, r, y0 + h, y0 + h + min(0.25, 1.5 * r), "fabric", group, "prop")]
    # a low thing on the floor or a shelf: a basket, a crate, a stool
    h = 0.15 + 0.35 * rng.random()
    return [Box((x0, y0, z0), (x1, y0 + h, z1), mat, group, "prop")]


def clutter_props(scene: Scene, density: float, rng: np.random.Generator, *, first_group: int,
                  existing: list[Box | Cylinder]) -> list[Box | Cylinder]:
    """Small props (``density`` per metre of wall) against the walls, beside and on furniture.

    They keep out of the camera's lane (the same clearance as the scene's obstacles), out of
    the openings and off the other props' footprints (so they touch furniture without entering
    it); a third of the attempts go on top of an existing part whose top is 0.3-1.3 m high.

    Parameters
    ----------
    scene : Scene
    density : float
        Props per metre of wall (attempts: some do not fit and are dropped).
    rng : numpy.random.Generator
    first_group : int
        Obstacle group number of the first prop (each prop is its own group).
    existing : list
        The scene's obstacle parts.

    Returns
    -------
    list of Box and Cylinder
    """
    out: list[Box | Cylinder] = []
    if density <= 0:
        return out
    fps = [footprint(p) for p in existing]
    tops = [p for p in existing if isinstance(p, Box) and not p.yaw and 0.3 <= p.hi[1] <= 1.3
            and p.kind not in ("bookcase", "sofa", "armchair")
            and (p.hi[0] - p.lo[0]) >= 0.2 and (p.hi[2] - p.lo[2]) >= 0.2]
    covered: dict[int, list[tuple[float, float, float, float]]] = {}
    group = first_group
    for side, along, depth in _free_band(scene):
        if depth < 0.1:
            continue
        n = int(rng.poisson(density * along))
        for _ in range(n):
            w = 0.08 + 0.4 * rng.random() ** 1.3
            d = min(0.08 + 0.4 * rng.random() ** 1.3, depth)
            a = (along - w) * rng.random()
            on_top = tops and rng.random() < 0.33
            if on_top:
                t = tops[int(rng.integers(len(tops)))]
                tw, td = t.hi[0] - t.lo[0], t.hi[2] - t.lo[2]
                w, d = min(w, 0.8 * tw), min(d, 0.8 * td)
                x0 = t.lo[0] + (tw - w) * rng.random()
                z0 = t.lo[2] + (td - d) * rng.random()
                fp = (x0, z0, x0 + w, z0 + d)
                taken = covered.setdefault(id(t), [])
                if any(_overlap(fp, q, 0.01) for q in taken):
                    continue
                taken.append(fp)
                out += _small_parts(rng, fp, t.hi[1], group)
                group += 1
                continue
            b = max(depth - d, 0.0) * rng.random() ** 2.5  # mostly right against the wall
            fp = _place(side, a, b, w, d, scene)
            if any(o.side == side and not (fp[3] < o.z0 - 0.05 or fp[1] > o.z1 + 0.05)
                   for o in scene.openings):
                continue
            if fp[0] < 0 or fp[1] < 0 or fp[2] > scene.width or fp[3] > scene.length:
                continue
            if any(_overlap(fp, q, 0.01) for q in fps):
                continue
            parts = _small_parts(rng, fp, 0.0, group)
            fps.append(fp)
            out += parts
            group += 1
    return out


def _overlap(a: tuple[float, float, float, float], b: tuple[float, float, float, float],
             margin: float) -> bool:
    return not (a[2] + margin <= b[0] or b[2] + margin <= a[0] or a[3] + margin <= b[1]
                or b[3] + margin <= a[1])


def _window(scene: Scene, rng: np.random.Generator) -> WallItem | None:
    """A window on a wall where it meets no opening and no other wall item (``None``: no room)."""
    sides = ("left", "right") if scene.kind == "corridor" else ("left", "right", "back", "front")
    for _ in range(12):
        side = sides[int(rng.integers(len(sides)))]
        length = scene.length if side in ("left", "right") else scene.width
        w = 0.8 + 1.2 * rng.random()
        if w > length - 0.6:
            continue
        u0 = 0.3 + (length - 0.6 - w) * rng.random()
        v0 = 0.75 + 0.35 * rng.random()
        v1 = min(v0 + 1.0 + 0.5 * rng.random(), scene.height - 0.15)
        if v1 - v0 < 0.5:
            continue
        blocked = [(o.z0, o.z1) for o in scene.openings if o.side == side]
        blocked += [(it.u0, it.u1) for it in scene.wall_items if it.side == side]
        if all(u0 + w + 0.1 < a or u0 - 0.1 > b for a, b in blocked):
            return WallItem(side, "window", u0, u0 + w, v0, v1)
    return None


# -- camera effects ----------------------------------------------------------------------------
class CameraEffects:
    """The photometric part of a :class:`Look` for frames of one size (per-video buffers kept).

    Parameters
    ----------
    look : Look
    size : (width, height)
    seed : int
        The video's seed (the noise bank and each frame's draws).
    """

    def __init__(self, look: Look, size: tuple[int, int], seed: int) -> None:
        w, h = int(size[0]), int(size[1])
        self.look, self.size, self.seed = look, (w, h), int(seed)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        nx, ny = (xx + 0.5) / w * 2 - 1, (yy + 0.5) / h * 2 - 1
        rr = (nx * nx + ny * ny) / 2
        ramp = math.cos(look.gradient_angle) * nx + math.sin(look.gradient_angle) * ny
        gain = look.gain * (1.0 - look.vignette * rr) * (1.0 + look.gradient * ramp / math.sqrt(2))
        self.gain = np.repeat(np.maximum(gain, 0.0).astype(np.float32)[..., None], 3, axis=2)
        # white balance and saturation as one colour matrix (RGB in, RGB out)
        wb = np.diag([math.exp(look.white_balance), math.exp(look.tint), math.exp(-look.white_balance)])
        lum = np.array([[0.299, 0.587, 0.114]] * 3)
        sat = look.saturation * np.eye(3) + (1 - look.saturation) * lum
        self.colour = (sat @ wb).astype(np.float32)
        self.lut = np.clip(255.0 * (np.arange(256) / 255.0) ** (1.0 / look.gamma) + 0.5, 0, 255
                           ).astype(np.uint8)
        rng = np.random.Generator(np.random.PCG64([self.seed, 4246, w, h]))
        mono = rng.standard_normal((2, h + 16, w + 16, 1), dtype=np.float32)
        chroma = rng.standard_normal((2, h + 16, w + 16, 3), dtype=np.float32)
        self.bank = 0.8 * mono + 0.6 * chroma  # unit variance, mostly luminance

    def frame_params(self, frame_index: int) -> dict[str, float]:
        """This frame's draws: ``flicker`` (gain factor), ``streak`` (px), ``angle``, ``jpeg``."""
        rng = np.random.Generator(np.random.PCG64([self.seed, 4243, int(frame_index) + 1]))
        r = rng.random(4)
        z = float(rng.standard_normal())
        lk = self.look
        streak = lk.motion_blur * float(r[1]) if r[0] < 0.5 else 0.0
        q = 0 if lk.jpeg <= 0 else int(min(max(lk.jpeg + int(round(10 * r[3] - 5)), 1), 100))
        return {"flicker": math.exp(lk.flicker * z), "streak": streak,
                "angle": float(math.pi * r[2]), "jpeg": q}

    def apply(self, rgb: np.ndarray, frame_index: int) -> np.ndarray:
        """The camera's effects on a clean frame (uint8 RGB, not modified): a new uint8 RGB.

        Order: defocus, motion streak, colour matrix (white balance, saturation), gain
        (auto-exposure, exposure error, vignette, gradient, flicker), contrast, sensor noise,
        clip, tone curve, JPEG.

        Parameters
        ----------
        rgb : numpy.ndarray
            ``(H, W, 3)`` uint8, as rendered without noise.
        frame_index : int
            Picks the frame's noise, flicker, motion blur and JPEG quality (>= -1).

        Returns
        -------
        numpy.ndarray
        """
        w, h = self.size
        if rgb.shape != (h, w, 3):
            raise ValueError(f"frame shape {rgb.shape} does not match {w}x{h}")
        lk = self.look
        fp = self.frame_params(frame_index)
        img = cv2.GaussianBlur(rgb, (0, 0), max(lk.defocus, 0.3))
        if fp["streak"] >= 1.0:
            img = cv2.filter2D(img, -1, motion_kernel(fp["streak"], fp["angle"]),
                               borderType=cv2.BORDER_REFLECT)
        lin = cv2.transform(img.astype(np.float32), self.colour)
        gain = fp["flicker"]
        if lk.exposure is not None:  # auto-exposure on the clean frame's mean grey level
            mean = float(rgb[::4, ::4].mean())
            gain *= min(max((lk.exposure / max(mean, 1.0)) ** 0.8, 0.25), 4.0)
        f: np.ndarray = np.asarray(cv2.multiply(lin, self.gain, scale=gain), np.float32)
        if lk.contrast != 1.0:
            mid = float(lk.exposure if lk.exposure is not None else 118.0)
            f *= np.float32(lk.contrast)
            f += np.float32((1.0 - lk.contrast) * mid)
        np.maximum(f, 0.0, out=f)
        std = np.asarray(cv2.sqrt(f * np.float32(lk.shot_noise ** 2) + np.float32(lk.read_noise ** 2)),
                         np.float32)
        rng = np.random.Generator(np.random.PCG64([self.seed, 4243, int(frame_index) + 1, 1]))
        bank, oy, ox = (int(v) for v in rng.integers(0, (len(self.bank), 16, 16)))
        f += std * self.bank[bank, oy:oy + h, ox:ox + w]
        np.clip(f, 0.0, 255.0, out=f)
        out = cv2.LUT(f.astype(np.uint8), self.lut)
        if fp["jpeg"]:
            ok, buf = cv2.imencode(".jpg", cv2.cvtColor(out, cv2.COLOR_RGB2BGR),
                                   [cv2.IMWRITE_JPEG_QUALITY, int(fp["jpeg"])])
            dec = cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else None
            if dec is None:  # pragma: no cover - OpenCV always encodes a uint8 image
                raise OSError("JPEG encoding failed")
            out = cv2.cvtColor(dec, cv2.COLOR_BGR2RGB)
        return out


def motion_kernel(length: float, angle: float) -> np.ndarray:
    """A normalised line kernel ``length`` pixels long at ``angle`` radians (a motion streak)."""
    n = int(math.ceil(length)) | 1
    k = np.zeros((n, n), np.float32)
    c = (n - 1) / 2
    for s in np.linspace(-length / 2, length / 2, 4 * n):
        x, y = c + s * math.cos(angle), c + s * math.sin(angle)
        k[min(max(int(round(y)), 0), n - 1), min(max(int(round(x)), 0), n - 1)] += 1.0
    return (k / k.sum()).astype(np.float32)
