"""Vectorised ray casting of a :class:`~monoobs.synth.scene.Scene` into an RGB frame, an exact
label mask and a depth map.

Stages, each over all pixels at once (numpy) or over an obstacle's screen rectangle:

1. *Rays*: one per pixel centre from the pinhole camera, in world coordinates (no BLAS, so the
   arithmetic is the same on every machine).
2. *Room*: the camera is inside the box, so each ray leaves it through the nearest of the six
   planes (slab test); recesses replace the wall hit inside each opening's screen rectangle.
3. *Obstacles*: axis-aligned boxes (slab test) and vertical cylinders (the quadratic plus the top
   cap), each within the screen rectangle of its clipped bounding box; the nearest hit wins.
4. *Labels*: every surface has a class (wall, floor, ceiling, object) so the mask is exact at
   every pixel centre.  The depth is the camera-z distance of the hit.
5. *Texture*: each surface owns an image in one texture atlas (albedo with the lighting baked
   in: ceiling luminaires, an ambient term, darkened corners, contact shadows under obstacles) at
   four mip levels; the hit's surface coordinates become atlas coordinates at the level that
   matches the pixel's footprint, sampled bilinearly with ``cv2.remap``.
6. *Camera*: specular spots of the luminaires on glossy floors, vignetting, a slight blur and
   sensor noise (stronger in dim scenes).

Why one module of ~750 lines: the compiled scene (:class:`SceneModel`) and the
:class:`Renderer` that casts rays against it share private array layouts (surfaces as stacked
planes, texture atlases, per-band slices) that would otherwise have to become a public
interface between two modules; the module is the renderer and nothing else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import cv2
import numpy as np

from monoobs.labels import CEILING, FLOOR, OBJECT, WALL
from monoobs.synth import textures
from monoobs.synth.camera import HFOV_DEG, Intrinsics, Pose
from monoobs.synth.scene import Box, Cylinder, Scene

N_LEVELS = 4
_PAD = 2
_LIGHT_DENS = 12.0  # light-map samples per metre
_NEAR = 0.02
_BAND = 60  # image rows per band: a band's working arrays fit in a 2 MB L2 cache


@dataclass
class Surface:
    """One textured planar (or cylindrical) patch with a class label.

    Surface coordinates ``(u, v)`` in metres: on an x-facing plane ``(z, y)``, on a y-facing
    plane ``(z, x)``, on a z-facing plane ``(x, y)``; on a cylinder's side ``(arc length, y)``.
    """

    label: int
    axis: int  # 0, 1, 2 for planes facing x, y, z; 3 for a cylinder's side
    const: float  # the plane's coordinate along ``axis`` (cylinder: unused)
    u_lo: float
    u_len: float
    v_lo: float
    v_len: float
    normal_sign: float  # +1 / -1: the side of the plane that is lit and seen
    material: str
    tex_key: tuple[int, ...]
    gloss: float = 0.0
    kind: str = "room"  # room, recess, object
    cyl: tuple[float, float, float] | None = None  # (x, z, radius) for a cylinder's side
    rot: tuple[float, float, float] | None = None  # (x, z, yaw): a turned box's face

    def world(self, uu: np.ndarray, vv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points ``(..., 3)`` and normals ``(..., 3)`` of surface coordinates."""
        p = np.zeros(uu.shape + (3,), np.float64)
        n = np.zeros_like(p)
        if self.axis == 3:
            assert self.cyl is not None
            cx, cz, r = self.cyl
            a = uu / r
            p[..., 0], p[..., 1], p[..., 2] = cx + r * np.cos(a), vv, cz + r * np.sin(a)
            n[..., 0], n[..., 2] = np.cos(a), np.sin(a)
            return p, n
        ua, va = _UV_AXES[self.axis]
        p[..., self.axis] = self.const
        p[..., ua] = uu
        p[..., va] = vv
        n[..., self.axis] = self.normal_sign
        if self.rot is not None:
            cx, cz, yaw = self.rot
            cs, sn = math.cos(yaw), math.sin(yaw)
            x, z = p[..., 0] - cx, p[..., 2] - cz
            p[..., 0], p[..., 2] = cx + cs * x + sn * z, cz - sn * x + cs * z
            nx, nz = n[..., 0].copy(), n[..., 2].copy()
            n[..., 0], n[..., 2] = cs * nx + sn * nz, -sn * nx + cs * nz
        return p, n


#: (u axis, v axis) of a plane facing x, y, z
_UV_AXES = {0: (2, 1), 1: (2, 0), 2: (0, 1)}


def _box_faces(lo: tuple[float, float, float], hi: tuple[float, float, float], label: int,
               material: str, key: tuple[int, ...], *, inward: bool, kind: str,
               labels: tuple[int, ...] | None = None, gloss: float = 0.0) -> list[Surface]:
    """The six faces of a box in sid order ``2 * axis + (hi side)``."""
    out = []
    for axis in range(3):
        ua, va = _UV_AXES[axis]
        for side in range(2):
            const = hi[axis] if side else lo[axis]
            sign = (-1.0 if side else 1.0) if inward else (1.0 if side else -1.0)
            lab = labels[2 * axis + side] if labels else label
            out.append(Surface(lab, axis, const, lo[ua], hi[ua] - lo[ua], lo[va], hi[va] - lo[va],
                               sign, material, key, gloss if (axis == 1 and side == 0) else 0.0, kind))
    return out


_ROOM_LABELS = (WALL, WALL, FLOOR, CEILING, WALL, WALL)
_TINT_NAMES = {WALL: "wall", FLOOR: "floor", CEILING: "ceiling", OBJECT: "object"}
#: in a building's scenes, obstacles of one material come in this many looks (the building's
#: props: the paper's obstacle courses rearranged one lab's boxes, chairs and bins)
N_PROPS = 4


class SceneModel:
    """A scene compiled for rendering: surfaces, obstacle arrays and the lit texture atlas."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        lo, hi = scene.bounds
        gloss = textures.GLOSS.get(scene.floor_material, 0.0)
        mats = (scene.wall_material, scene.wall_material, scene.floor_material,
                scene.ceiling_material, scene.wall_material, scene.wall_material)
        self.surfaces: list[Surface] = []
        for i, s in enumerate(_box_faces(lo, hi, WALL, "", (0,), inward=True, kind="room",
                                         labels=_ROOM_LABELS, gloss=gloss)):
            s.material, s.tex_key = mats[i], (0, i)
            self.surfaces.append(s)
        # recesses: 6 faces each (the face towards the corridor is open and never hit)
        self.recesses: list[tuple[int, tuple[float, ...], tuple[float, ...], int]] = []
        for k, o in enumerate(scene.openings):
            if o.side == "left":
                rlo, rhi, open_side = (-o.depth, 0.0, o.z0), (0.0, o.top, o.z1), 1
            else:
                rlo, rhi, open_side = (scene.width, 0.0, o.z0), (scene.width + o.depth, o.top, o.z1), 0
            base = len(self.surfaces)
            faces = _box_faces(rlo, rhi, WALL, scene.wall_material, (1, k), inward=True,
                               kind="recess", labels=_ROOM_LABELS, gloss=gloss)
            for i, f in enumerate(faces):
                f.material = mats[i]
                f.tex_key = (1, k, i)
            self.surfaces += faces
            self.recesses.append((base, rlo, rhi, open_side))
        # obstacles
        self.parts: list[tuple[int, Box | Cylinder]] = []
        mat_ids = {m: i for i, m in enumerate(sorted(textures.MATERIALS))}
        for p in scene.obstacles:
            base = len(self.surfaces)
            key = (2, p.group, mat_ids.get(p.material, 0))
            if isinstance(p, Cylinder):
                circ = 2 * math.pi * p.radius
                self.surfaces.append(Surface(OBJECT, 3, 0.0, 0.0, circ, p.y0, p.y1 - p.y0, 1.0,
                                             p.material, key, kind="object", cyl=(p.x, p.z, p.radius)))
                for side, y in ((0, p.y0), (1, p.y1)):
                    self.surfaces.append(Surface(OBJECT, 1, y, p.z - p.radius, 2 * p.radius,
                                                 p.x - p.radius, 2 * p.radius, 1.0 if side else -1.0,
                                                 p.material, key, kind="object"))
            else:
                faces = _box_faces(p.lo, p.hi, OBJECT, p.material, key, inward=False, kind="object")
                if p.yaw:
                    for f in faces:
                        f.rot = (p.centre[0], p.centre[2], p.yaw)
                self.surfaces += faces
            self.parts.append((base, p))
        self.labels = np.array([s.label for s in self.surfaces], np.uint8)
        self.part_corners = np.array([p.corners() if isinstance(p, Box) else _corners(p.lo, p.hi)
                                      for _, p in self.parts], np.float64).reshape(-1, 8, 3)
        self.level_labels = np.repeat(self.labels, N_LEVELS)
        self._build_atlas()

    # -- textures and lighting ------------------------------------------------------------
    def _texture(self, s: Surface, h: int, w: int, cache: dict) -> np.ndarray:
        scene = self.scene
        dens = scene.texel_density
        key = s.tex_key
        if s.kind == "object":
            # one texture per (obstacle, material), cut per face: an object's faces match
            big = cache.get(key)
            if big is None or big.shape[0] < h or big.shape[1] < w:
                p_ext = max(h, w, 8)
                if scene.palette_seed is None:
                    rng = np.random.Generator(np.random.PCG64([scene.seed, *key]))
                else:  # one building: its props (N_PROPS of each material) are rearranged
                    rng = np.random.Generator(np.random.PCG64(
                        [scene.palette_seed, 6, key[2], key[1] % N_PROPS]))
                big = textures.make_texture(s.material, rng, max(h, p_ext), max(w, p_ext), dens)
                tint = (scene.tints or {}).get(f"object {key[1]} {s.material}")
                if tint is not None:  # a randomised home palette's furniture colour
                    _retint(big, tint)
                cache[key] = big
            return big[:h, :w].copy()
        rng = np.random.Generator(np.random.PCG64([scene.seed, *key]))
        if scene.palette_seed is None:
            tex = textures.make_texture(s.material, rng, h, w, dens)
        else:  # one building: the building's colour and pattern, the scene's own noise
            prng = np.random.Generator(np.random.PCG64([scene.palette_seed, 5, int(s.label)]))
            tex = textures.make_texture(s.material, cast(np.random.Generator, textures.SplitRng(prng, rng)),
                                         h, w, dens)
        tints = scene.tints
        if tints and _TINT_NAMES[int(s.label)] in tints:
            # a randomised palette: the texture's pattern in the given mean colour
            _retint(tex, tints[_TINT_NAMES[int(s.label)]])
        if s.kind == "room" and s.label == WALL:
            self._paint_wall(tex, s, rng)
        return tex

    @staticmethod
    def _wall_side(s: Surface) -> str:
        return {(0, 0): "left", (0, 1): "right", (2, 0): "back", (2, 1): "front"}[
            (s.axis, int(s.const > 0))]

    def _paint_windows(self, tex: np.ndarray, s: Surface) -> None:
        """Windows on a lit wall texture (0..255): a bright view out, a frame, a glow around."""
        scene = self.scene
        side = self._wall_side(s)
        wins = [it for it in scene.wall_items if it.kind == "window" and it.side == side]
        if not wins:
            return
        dens = scene.texel_density
        h, w = tex.shape[:2]
        for k, it in enumerate(wins):
            rng = np.random.Generator(np.random.PCG64([scene.seed, 4248, k]))
            x0, x1 = int((it.u0 - s.u_lo) * dens), int((it.u1 - s.u_lo) * dens)
            y0, y1 = int((it.v0 - s.v_lo) * dens), int((it.v1 - s.v_lo) * dens)
            x0, x1, y0, y1 = max(x0, 0), min(x1, w), max(y0, 0), min(y1, h)
            if x1 - x0 < 6 or y1 - y0 < 6:
                continue
            # the glow: daylight on the wall around the window, fading over ~0.5 m
            yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
            dx = np.maximum(np.maximum(x0 - xx, xx - x1), 0.0)
            dy = np.maximum(np.maximum(y0 - yy, yy - y1), 0.0)
            glow = 1.0 + (0.25 + 0.35 * float(rng.random())) * np.exp(-np.sqrt(dx * dx + dy * dy) / (0.5 * dens))
            tex *= glow[..., None]
            # the view out: bright sky above, a paler, greener band below (rows grow upward)
            t = (np.arange(y1 - y0, dtype=np.float32) / max(y1 - y0 - 1, 1))[:, None, None]
            sky = np.array([228, 236, 250], np.float32) * (0.9 + 0.1 * float(rng.random()))
            low = np.array([196, 204, 186], np.float32) * (0.85 + 0.15 * float(rng.random()))
            view = low + (sky - low) * t
            view = view + 10.0 * (textures.fbm(rng, y1 - y0, x1 - x0, 0.3 * dens, 3)[..., None])
            tex[y0:y1, x0:x1] = np.broadcast_to(view, (y1 - y0, x1 - x0, 3))
            # the frame and the mullions (white paint or wood)
            fc = np.array([215, 212, 205] if rng.random() < 0.6 else [120, 85, 55], np.float32)
            fw = max(int(0.05 * dens), 1)
            mx, my = (x0 + x1) // 2, y0 + int((y1 - y0) * (0.55 + 0.2 * float(rng.random())))
            for sl in ((slice(y0, y0 + fw), slice(x0, x1)), (slice(y1 - fw, y1), slice(x0, x1)),
                       (slice(y0, y1), slice(x0, x0 + fw)), (slice(y0, y1), slice(x1 - fw, x1)),
                       (slice(y0, y1), slice(mx - fw // 2, mx + fw // 2 + 1)),
                       (slice(my - fw // 2, my + fw // 2 + 1), slice(x0, x1))):
                tex[sl] = fc
            # a sill below
            tex[max(y0 - fw, 0):y0, max(x0 - fw, 0):min(x1 + fw, w)] = fc * 0.9
        np.clip(tex, 0.0, 255.0, out=tex)

    def _paint_wall(self, tex: np.ndarray, s: Surface, rng: np.random.Generator) -> None:
        scene = self.scene
        dens = scene.texel_density
        side = self._wall_side(s)
        textures.paint_skirting(tex, rng, int(round(0.1 * dens)) if rng.random() < 0.7 else 0)
        for it in scene.wall_items:
            if it.side != side:
                continue
            box = (int((it.u0 - s.u_lo) * dens), int((it.u1 - s.u_lo) * dens),
                   int((it.v0 - s.v_lo) * dens), int((it.v1 - s.v_lo) * dens))
            if it.kind == "door":
                textures.paint_door(tex, rng, *box, dens)
            elif it.kind == "window":
                continue  # painted on the lit texture (it is bright), see _paint_windows
            else:
                textures.paint_picture(tex, rng, *box, dens)

    def _irradiance(self, s: Surface, h: int, w: int) -> np.ndarray:
        """Light reaching the surface, ``(h, w)`` on a coarse grid (ambient + luminaires)."""
        scene = self.scene
        uu = s.u_lo + (np.arange(w) + 0.5) / w * s.u_len
        vv = s.v_lo + (np.arange(h) + 0.5) / h * s.v_len
        U, V = np.meshgrid(uu, vv)
        p, n = s.world(U, V)
        e = np.zeros((h, w), np.float64)
        for li in scene.lights:
            d = np.array([li.x, li.y - 0.02, li.z]) - p
            r2 = np.maximum(np.einsum("...k,...k->...", d, d), 0.05)
            cos_i = np.maximum(np.einsum("...k,...k->...", d, n), 0.0)
            cos_e = np.maximum(d[..., 1], 0.0)
            e += li.power * cos_i * cos_e / (r2 * r2)
        # the ceiling sees no luminaire directly, only light bounced off the floor and walls
        amb = scene.ambient * (1.35 if s.label == CEILING else 1.0)
        if s.kind == "recess":
            # dimmer the deeper inside the recess (side corridors fade into the dark)
            depth_in = np.maximum(np.maximum(-p[..., 0], p[..., 0] - scene.width), 0.0)
            amb = amb * 0.7 * (0.45 + 0.55 * np.exp(-depth_in / 2.5))
            e *= 0.6
        out = amb + e
        if s.kind in ("room", "recess") and s.axis != 3:
            # darker towards the edges of each face (corners collect less light)
            du = np.minimum(U - s.u_lo, s.u_lo + s.u_len - U)
            dv = np.minimum(V - s.v_lo, s.v_lo + s.v_len - V)
            out *= 1.0 - 0.22 * np.exp(-np.minimum(du, dv) / 0.3)
        if s.label == FLOOR:
            out *= 1.0 - self._contact_shadow(p)
        return out.astype(np.float32)

    def _contact_shadow(self, p: np.ndarray) -> np.ndarray:
        occ = np.zeros(p.shape[:-1], np.float64)
        for _, part in self.parts:
            lo, hi = part.lo, part.hi
            soft = 0.06 + 0.25 * lo[1]
            strength = 0.55 * math.exp(-lo[1] / 0.6)
            px, pz = p[..., 0], p[..., 2]
            if isinstance(part, Box) and part.yaw:  # into the turned box's own frame
                cx, _, cz = part.centre
                cs, sn = math.cos(part.yaw), math.sin(part.yaw)
                x, z = px - cx, pz - cz
                px, pz = cx + cs * x - sn * z, cz + sn * x + cs * z
            dx = np.maximum(np.maximum(lo[0] - px, px - hi[0]), 0.0)
            dz = np.maximum(np.maximum(lo[2] - pz, pz - hi[2]), 0.0)
            occ = np.maximum(occ, strength * np.exp(-(dx * dx + dz * dz) / (2 * soft * soft)))
        return occ

    def _shade(self, s: Surface, albedo: np.ndarray) -> np.ndarray:
        h, w = albedo.shape[:2]
        lh = max(int(math.ceil(s.v_len * _LIGHT_DENS)), 2)
        lw = max(int(math.ceil(s.u_len * _LIGHT_DENS)), 2)
        if s.axis == 3:
            lw = max(lw, 16)
        e = self._irradiance(s, lh, lw)
        shade = (255.0 * self.scene.light_level) * np.clip(e, 0.0, 2.5) ** 0.55
        shade = cv2.resize(shade.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
        out = albedo * shade[..., None]
        np.clip(out, 0.0, 255.0, out=out)
        return out

    def _paint_lights(self, tex: np.ndarray, s: Surface) -> None:
        dens = self.scene.texel_density
        for li in self.scene.lights:
            sx, sz = li.size
            u0, u1 = (li.z - sz / 2 - s.u_lo) * dens, (li.z + sz / 2 - s.u_lo) * dens
            v0, v1 = (li.x - sx / 2 - s.v_lo) * dens, (li.x + sx / 2 - s.v_lo) * dens
            iu0, iu1, iv0, iv1 = (int(max(a, 0)) for a in (u0, u1, v0, v1))
            if iu1 > iu0 and iv1 > iv0:
                glow = 235.0 + 20.0 * min(self.scene.light_level, 1.0)
                tex[iv0:iv1, iu0:iu1] = glow
                rim = max(int(0.02 * dens), 1)
                tex[iv0:iv0 + rim, iu0:iu1] = 150.0
                tex[max(iv1 - rim, 0):iv1, iu0:iu1] = 150.0

    def _build_atlas(self) -> None:
        dens = self.scene.texel_density
        cache: dict = {}
        levels: list[list[np.ndarray]] = []
        for s in self.surfaces:
            h = max(int(math.ceil(s.v_len * dens)), 2)
            w = max(int(math.ceil(s.u_len * dens)), 2)
            if max(h, w) > 30000:
                raise ValueError("scene too large for the texture atlas (30,000 texels a side)")
            tex = self._shade(s, self._texture(s, h, w, cache))
            if s.kind == "object" and s.axis != 3:
                # worn, shadowed edges where faces meet (a bevel / contact line, 1.5 cm): the
                # faces of one object stay distinguishable (not on a cylinder's unrolled side)
                e = max(int(round(0.015 * dens)), 1)
                for sl in ((slice(0, e), slice(None)), (slice(h - e, h), slice(None)),
                           (slice(None), slice(0, e)), (slice(None), slice(w - e, w))):
                    tex[sl] *= 0.7
            if s.kind == "room" and s.label == CEILING:
                self._paint_lights(tex, s)
            if s.kind == "room" and s.label == WALL and self.scene.wall_items:
                self._paint_windows(tex, s)
            img = tex.astype(np.uint8)
            pyr: list[np.ndarray] = [img]
            for _ in range(N_LEVELS - 1):
                prev = pyr[-1]
                pyr.append(np.asarray(cv2.pyrDown(prev)) if min(prev.shape[:2]) >= 2 else prev)
            levels.append(pyr)
        # shelf packing of every (surface, level) block, padded by replication
        blocks = [(si, li, lv) for si, pyr in enumerate(levels) for li, lv in enumerate(pyr)]
        width = max(4096, max(b[2].shape[1] for b in blocks) + 2 * _PAD)
        order = sorted(range(len(blocks)), key=lambda i: (-blocks[i][2].shape[0], i))
        pos: dict[int, tuple[int, int]] = {}
        x = y = shelf_h = 0
        for i in order:
            bh, bw = blocks[i][2].shape[0] + 2 * _PAD, blocks[i][2].shape[1] + 2 * _PAD
            if x + bw > width:
                x, y, shelf_h = 0, y + shelf_h, 0
            pos[i] = (x, y)
            x += bw
            shelf_h = max(shelf_h, bh)
        height = y + shelf_h
        if height > 32000:
            raise ValueError("scene too large for the texture atlas")
        atlas = np.zeros((height, width, 3), np.uint8)
        n = len(self.surfaces)
        kx = np.zeros((n, N_LEVELS), np.float32)
        ky = np.zeros_like(kx)
        bx = np.zeros_like(kx)
        by = np.zeros_like(kx)
        for i, (si, li, lv) in enumerate(blocks):
            x0, y0 = pos[i]
            padded = cv2.copyMakeBorder(lv, _PAD, _PAD, _PAD, _PAD, cv2.BORDER_REPLICATE)
            atlas[y0:y0 + padded.shape[0], x0:x0 + padded.shape[1]] = padded
            s = self.surfaces[si]
            kx[si, li] = lv.shape[1] / max(s.u_len, 1e-6)
            ky[si, li] = lv.shape[0] / max(s.v_len, 1e-6)
            bx[si, li] = x0 + _PAD - 0.5 - s.u_lo * kx[si, li]
            by[si, li] = y0 + _PAD - 0.5 - s.v_lo * ky[si, li]
        # RGBA: cv2.remap gathers 4-byte texels much faster than 3-byte ones
        self.atlas = cv2.cvtColor(atlas, cv2.COLOR_RGB2RGBA)
        self.kx, self.ky = kx.ravel(), ky.ravel()
        self.bx, self.by = bx.ravel(), by.ravel()


def compile_scene(scene: Scene) -> SceneModel:
    """The scene's compiled model (built once per scene object, then cached on it)."""
    model = scene._cache.get("model")
    if model is None:
        model = SceneModel(scene)
        scene._cache["model"] = model
    return model


class Renderer:
    """Render frames of one scene at one size; keeps the per-size buffers between frames.

    Parameters
    ----------
    scene : Scene
    size : (width, height)
    hfov_deg : float
        Horizontal field of view.
    noise : bool
        Add sensor noise, blur and vignetting (off gives the clean shaded image).
    """

    def __init__(self, scene: Scene, size: tuple[int, int] = (640, 480), *,
                 hfov_deg: float = HFOV_DEG, noise: bool = True) -> None:
        w, h = int(size[0]), int(size[1])
        if w < 2 or h < 2:
            raise ValueError(f"frame size must be at least 2x2, got {w}x{h}")
        self.scene = scene
        self.model = compile_scene(scene)
        self.K = Intrinsics.from_fov((w, h), hfov_deg)
        self.size = (w, h)
        self.noise = noise
        f = self.K.f
        cols = (np.arange(w, dtype=np.float64) + 0.5 - self.K.cx) / f
        rows = (np.arange(h, dtype=np.float64) + 0.5 - self.K.cy) / f
        # C order throughout: astype() of a broadcast view may come out in Fortran order
        self.X = np.ascontiguousarray(np.broadcast_to(cols[None, :], (h, w)), dtype=np.float32)
        self.Y = np.ascontiguousarray(np.broadcast_to(rows[:, None], (h, w)), dtype=np.float32)
        d2 = self.X.astype(np.float64) ** 2 + self.Y.astype(np.float64) ** 2 + 1.0
        # texels per pixel at level 0 is t * G / sqrt(|d . n|); G2 = G ** 2
        self.G2 = ((d2 ** 1.25 / f * scene.texel_density) ** 2).astype(np.float32)
        yy, xx = np.mgrid[0:h, 0:w]
        rr = ((xx + 0.5 - w / 2) ** 2 + (yy + 0.5 - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
        self.vignette = np.repeat((1.0 - 0.28 * rr).astype(np.float32)[..., None], 3, axis=2)
        rng = np.random.Generator(np.random.PCG64([scene.seed, 77, w, h]))
        sigma = 1.8 + 4.0 * max(0.0, 1.0 - scene.light_level)
        mono = rng.standard_normal((3, h + 16, w + 16, 1), dtype=np.float32)
        chroma = rng.standard_normal((3, h + 16, w + 16, 3), dtype=np.float32)
        self.noise_bank = np.rint(sigma * (0.8 * mono + 0.45 * chroma)).astype(np.int16)

    # -- geometry -----------------------------------------------------------------------------
    def _setup(self, pose: Pose) -> tuple:
        """Per-frame constants: the camera basis and position, and the screen rectangles."""
        right, down, fw = pose.basis()
        o = [float(v) for v in pose.position]
        recess_rects = []
        for _, rlo, rhi, open_side in self.model.recesses:
            # the opening: the face of the recess box that lies in the room's wall plane
            x_wall = rhi[0] if open_side == 1 else rlo[0]
            recess_rects.append(self._rect(pose, np.array([x_wall, rlo[1], rlo[2]]),
                                           np.array([x_wall, rhi[1], rhi[2]])))
        return right, down, fw, o, recess_rects, self._part_rects(pose)

    def geometry(self, pose: Pose) -> dict[str, np.ndarray]:
        """Per-pixel nearest hit: ``t`` (camera depth), ``sid``, ``u``, ``v``, ``dn``."""
        setup = self._setup(pose)
        h = self.size[1]
        bands = [self._band(setup, r0, min(r0 + _BAND, h)) for r0 in range(0, h, _BAND)]
        return {k: np.concatenate([b[k] for b in bands]) for k in bands[0]}

    def _band(self, setup: tuple, r0: int, r1: int) -> dict[str, np.ndarray]:
        """:meth:`geometry` for image rows ``r0:r1`` (bands keep the work in the CPU cache)."""
        right, down, fw, o, recess_rects, part_rects = setup
        scene = self.scene
        X, Y = self.X[r0:r1], self.Y[r0:r1]
        d = []
        for k in range(3):
            dk = X * np.float32(right[k])
            dk += Y * np.float32(down[k])
            dk += np.float32(fw[k])
            d.append(dk)
        hi = (scene.width, scene.height, scene.length)
        with np.errstate(divide="ignore"):
            inv = [np.float32(1.0) / c for c in d]
        # inside the box one plane of each pair is ahead (t > 0) and the other behind (t < 0)
        ts = [np.maximum(inv[k] * np.float32(hi[k] - o[k]), inv[k] * np.float32(-o[k])) for k in range(3)]
        g = self._nearest_face(ts, d, o, 0)
        for (base, rlo, rhi, open_side), rect in zip(self.model.recesses, recess_rects, strict=True):
            sl = _band_slice(rect, r0, r1)
            if sl is not None:
                self._recess(g, sl, d, inv, o, base, rlo, rhi, open_side)
        for (base, part), rect in zip(self.model.parts, part_rects, strict=True):
            sl = _band_slice(rect, r0, r1)
            if sl is None:
                continue
            dd, ii = [c[sl] for c in d], [c[sl] for c in inv]
            if isinstance(part, Cylinder):
                self._cylinder(g, sl, dd, ii, o, base, part)
            else:
                if part.yaw:
                    dd, ii, ob = self._to_box_frame(part, dd, ii, o)
                    self._box(g, sl, dd, ii, ob, base, part.lo, part.hi)
                else:
                    self._box(g, sl, dd, ii, o, base, part.lo, part.hi)
        return g

    @staticmethod
    def _nearest_face(ts: list[np.ndarray], d: list[np.ndarray], o: list[float],
                      base: int) -> dict[str, np.ndarray]:
        """Given exit distances along each axis, the exit face's t, sid, u, v and ``|d . n|``."""
        tx, ty, tz = ts
        tyz = np.minimum(ty, tz)
        t = np.minimum(tx, tyz)
        isx = tx <= tyz
        isy = ty <= tz
        on_y = isy & ~isx
        on_z = ~(isy | isx)
        dx, dy, dz = d
        dsel = np.where(isx, dx, np.where(isy, dy, dz))
        # sid = base + 2 * axis + (exit through the high side), built in uint8
        code = on_y.view(np.uint8) << 1
        code |= on_z.view(np.uint8) << 2
        code |= (dsel > 0).view(np.uint8)
        sid = code.astype(np.int32)
        if base:
            sid += base
        px, py, pz = (np.float32(o[k]) + t * d[k] for k in range(3))
        u = np.where(on_z, px, pz)
        v = np.where(on_y, px, py)
        return {"t": t, "sid": sid, "u": u, "v": v, "dn": np.abs(dsel)}

    def _rect(self, pose: Pose, lo: np.ndarray, hi: np.ndarray) -> tuple[int, int, int, int] | None:
        """Pixel rectangle ``(r0, r1, c0, c1)`` covering a box (clipped at the near plane)."""
        return self._rect_points(pose, np.array(_corners(lo, hi)), _BOX_EDGES)

    def _rect_points(self, pose: Pose, corners: np.ndarray, edges: np.ndarray) -> tuple[int, int, int, int] | None:
        right, down, fw = pose.basis()
        q = corners - np.asarray(pose.position)
        cam = np.stack([q @ right, q @ down, q @ fw], -1)
        z = cam[:, 2]
        if np.all(z > _NEAR):
            pts = cam
        else:
            a, b = cam[edges[:, 0]], cam[edges[:, 1]]
            za, zb = a[:, 2], b[:, 2]
            keep_a, keep_b = a[za > _NEAR], b[zb > _NEAR]
            cross = (za > _NEAR) != (zb > _NEAR)
            s = (_NEAR - za[cross]) / (zb[cross] - za[cross])
            clip = a[cross] + s[:, None] * (b[cross] - a[cross])
            pts = np.concatenate([keep_a, keep_b, clip])
            if len(pts) == 0:
                return None
        K = self.K
        uu = K.cx + K.f * pts[:, 0] / pts[:, 2]
        vv = K.cy + K.f * pts[:, 1] / pts[:, 2]
        w, h = self.size
        c0, c1 = max(int(math.floor(uu.min())) - 1, 0), min(int(math.ceil(uu.max())) + 1, w)
        r0, r1 = max(int(math.floor(vv.min())) - 1, 0), min(int(math.ceil(vv.max())) + 1, h)
        if c1 <= c0 or r1 <= r0:
            return None
        return r0, r1, c0, c1

    @staticmethod
    def _merge(g: dict[str, np.ndarray], sl: tuple[slice, slice], hit: np.ndarray,
               vals: dict[str, np.ndarray]) -> None:
        for k, v in vals.items():
            np.copyto(g[k][sl], v, where=hit, casting="unsafe")

    def _recess(self, g, sl, d, inv, o, base, rlo, rhi, open_side) -> None:
        wall_sid = 0 if open_side == 1 else 1
        sub = {k: g[k][sl] for k in ("sid", "u", "v")}
        inside = (sub["sid"] == wall_sid) & (sub["u"] > rlo[2]) & (sub["u"] < rhi[2]) & (sub["v"] < rhi[1])
        if not inside.any():
            return
        ii = [c[sl] for c in inv]
        ts = [np.maximum(ii[k] * np.float32(rhi[k] - o[k]), ii[k] * np.float32(rlo[k] - o[k]))
              for k in range(3)]
        self._merge(g, sl, inside, self._nearest_face(ts, [c[sl] for c in d], o, base))

    def _part_rects(self, pose: Pose) -> list[tuple[int, int, int, int] | None]:
        """Screen rectangles of all obstacle parts at once (``None``: not in view)."""
        corners = self.model.part_corners
        if len(corners) == 0:
            return []
        right, down, fw = pose.basis()
        q = corners - np.asarray(pose.position)
        cam = np.stack([q @ right, q @ down, q @ fw], -1)
        z = cam[..., 2]
        front = np.asarray((z > _NEAR).all(axis=1))
        behind = np.asarray((z <= _NEAR).all(axis=1))
        K = self.K
        w, h = self.size
        with np.errstate(divide="ignore", invalid="ignore"):
            uu = K.cx + K.f * cam[..., 0] / z
            vv = K.cy + K.f * cam[..., 1] / z
        c0 = np.maximum(np.floor(uu.min(axis=1)) - 1, 0)
        c1 = np.minimum(np.ceil(uu.max(axis=1)) + 1, w)
        r0 = np.maximum(np.floor(vv.min(axis=1)) - 1, 0)
        r1 = np.minimum(np.ceil(vv.max(axis=1)) + 1, h)
        out: list[tuple[int, int, int, int] | None] = []
        for i in range(len(corners)):
            if behind[i]:
                out.append(None)
            elif front[i]:
                ok = c1[i] > c0[i] and r1[i] > r0[i]
                out.append((int(r0[i]), int(r1[i]), int(c0[i]), int(c1[i])) if ok else None)
            else:
                out.append(self._rect_points(pose, corners[i], _BOX_EDGES))
        return out

    @staticmethod
    def _to_box_frame(part: Box, dd: list[np.ndarray], ii: list[np.ndarray], o: list[float]):
        """Rays in a turned box's own frame (the inverse turn about its centre): t is unchanged."""
        cx, _, cz = part.centre
        cs, sn = np.float32(math.cos(part.yaw)), np.float32(math.sin(part.yaw))
        dx = cs * dd[0] - sn * dd[2]
        dz = sn * dd[0] + cs * dd[2]
        with np.errstate(divide="ignore"):
            ix, iz = np.float32(1.0) / dx, np.float32(1.0) / dz
        x, z = o[0] - cx, o[2] - cz
        c, s = math.cos(part.yaw), math.sin(part.yaw)
        ob = [cx + c * x - s * z, o[1], cz + s * x + c * z]
        return [dx, dd[1], dz], [ix, ii[1], iz], ob

    def _box(self, g, sl, dd, ii, o, base, lo, hi) -> None:
        with np.errstate(invalid="ignore"):
            near, far = [], []
            for k in range(3):
                a = np.float32(lo[k] - o[k]) * ii[k]
                b = np.float32(hi[k] - o[k]) * ii[k]
                near.append(np.minimum(a, b))
                far.append(np.maximum(a, b))
            tn = np.maximum(np.maximum(near[0], near[1]), near[2])
            tf = np.minimum(np.minimum(far[0], far[1]), far[2])
            hit = (tn <= tf) & (tn > _NEAR) & (tn < g["t"][sl])
        if not hit.any():
            return
        isx = (near[0] >= near[1]) & (near[0] >= near[2])
        isy = near[1] >= near[2]
        dsel = np.where(isx, dd[0], np.where(isy, dd[1], dd[2]))
        # the face seen is the low one when the ray travels towards +axis
        sid = np.where(isx, 0, np.where(isy, 2, 4)).astype(np.int32) + (dsel < 0) + base
        px, py, pz = (np.float32(o[k]) + tn * dd[k] for k in range(3))
        u = np.where(~(isx | isy), px, pz)
        v = np.where(isy & ~isx, px, py)
        self._merge(g, sl, hit, {"t": tn, "sid": sid, "u": u, "v": v, "dn": np.abs(dsel)})

    def _cylinder(self, g, sl, dd, ii, o, base, c: Cylinder) -> None:
        ox, oz = o[0] - c.x, o[2] - c.z
        dx, dy, dz = dd
        a = dx * dx + dz * dz
        b = 2.0 * (np.float32(ox) * dx + np.float32(oz) * dz)
        cc = np.float32(ox * ox + oz * oz - c.radius * c.radius)
        disc = b * b - 4.0 * a * cc
        with np.errstate(invalid="ignore", divide="ignore"):
            ts = (-b - np.sqrt(disc)) / (2.0 * a)
            y = o[1] + ts * dy
            side = (disc > 0) & (ts > _NEAR) & (y >= c.y0) & (y <= c.y1)
            # the top cap (seen from above) and the bottom cap (seen from below)
            cap_y = np.where(dy < 0, np.float32(c.y1), np.float32(c.y0))
            tc = (cap_y - np.float32(o[1])) * ii[1]
            px, pz = ox + tc * dx, oz + tc * dz
            cap = (tc > _NEAR) & (px * px + pz * pz <= c.radius * c.radius) & ~side
        hit_side = side & (ts < g["t"][sl])
        hit_cap = cap & (tc < g["t"][sl])
        hit = hit_side | hit_cap
        if not hit.any():
            return
        t = np.where(hit_side, ts, tc)
        sx, sz = ox + t * dx, oz + t * dz
        ang = np.arctan2(sz, sx)
        ang = np.where(ang < 0, ang + np.float32(2 * math.pi), ang)
        u_side = ang * np.float32(c.radius)
        u = np.where(hit_side, u_side, sz + np.float32(c.z))
        v = np.where(hit_side, o[1] + t * dy, sx + np.float32(c.x))
        sid = np.where(hit_side, base, base + 1 + (dy < 0)).astype(np.int32)
        dn_side = np.abs(sx * dx + sz * dz) / np.float32(c.radius)
        dn = np.where(hit_side, dn_side, np.abs(dy))
        self._merge(g, sl, hit, {"t": t, "sid": sid, "u": u, "v": v, "dn": dn})

    # -- shading ------------------------------------------------------------------------------
    def render(self, pose: Pose, *, frame_index: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(rgb uint8 (H, W, 3), mask uint8 (H, W), depth float32 (H, W))`` for ``pose``.

        ``frame_index`` (>= -1) picks the sensor noise, so a frame is a pure function of its
        inputs.
        """
        if frame_index < -1:
            raise ValueError(f"frame_index must be >= -1, got {frame_index}")
        m = self.model
        w, h = self.size
        setup = self._setup(pose)
        mask = np.empty((h, w), np.uint8)
        depth = np.empty((h, w), np.float32)
        mapx = np.empty((h, w), np.float32)
        mapy = np.empty((h, w), np.float32)
        for r0 in range(0, h, _BAND):
            r1 = min(r0 + _BAND, h)
            g = self._band(setup, r0, r1)
            # mip level from the pixel's footprint in texels, t * G / sqrt(|d . n|), squared
            t = g["t"]
            depth[r0:r1] = t
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                fp2 = t * t
                fp2 *= self.G2[r0:r1]
                fp2 /= g["dn"]
            lvl = (fp2 > 2.25).view(np.uint8)
            lvl += (fp2 > 9.0).view(np.uint8)
            lvl += (fp2 > 36.0).view(np.uint8)
            idx = g["sid"].astype(np.intp)
            idx *= N_LEVELS
            idx += lvl
            np.take(m.level_labels, idx, out=mask[r0:r1])
            mx, my = mapx[r0:r1], mapy[r0:r1]
            np.multiply(g["u"], np.take(m.kx, idx), out=mx)
            mx += np.take(m.bx, idx)
            np.multiply(g["v"], np.take(m.ky, idx), out=my)
            my += np.take(m.by, idx)
        img = cv2.remap(m.atlas, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        img = cv2.cvtColor(img, cv2.COLOR_RGBA2RGB)
        self._specular(img, mask, pose)
        if self.noise:
            img = cv2.GaussianBlur(img, (3, 3), 0.65)
            img = cv2.multiply(img, self.vignette, dtype=cv2.CV_8U)
            rng = np.random.Generator(np.random.PCG64([self.scene.seed, 78, frame_index + 1]))
            bank, oy, ox = (int(v) for v in rng.integers(0, (len(self.noise_bank), 16, 16)))
            img = cv2.add(img, self.noise_bank[bank, oy:oy + h, ox:ox + w], dtype=cv2.CV_8U)
        return img, mask, depth

    def _specular(self, img: np.ndarray, mask: np.ndarray, pose: Pose) -> None:
        """Add the luminaires' mirror images on a glossy floor as soft spots."""
        scene = self.scene
        gloss = textures.GLOSS.get(scene.floor_material, 0.0)
        if gloss <= 0 or not scene.lights:
            return
        K = self.K
        pts = np.array([[li.x, -li.y, li.z] for li in scene.lights])
        uv, z = K.project(pose, pts)
        h, w = mask.shape
        for li, (uc, vc), zc in zip(scene.lights, uv, z, strict=True):
            if zc < 0.3:
                continue
            dist = float(np.linalg.norm(np.array([li.x, -li.y, li.z]) - np.asarray(pose.position)))
            # a blurred, foreshortened mirror image of the luminaire (separable Gaussian)
            su = K.f * (0.015 + 0.25 * li.size[0] / dist)
            sv = K.f * (0.03 + 0.25 * li.size[1] / dist)
            r0, r1 = max(int(vc - 2.5 * sv), 0), min(int(vc + 2.5 * sv) + 1, h)
            c0, c1 = max(int(uc - 2.5 * su), 0), min(int(uc + 2.5 * su) + 1, w)
            if r1 <= r0 or c1 <= c0:
                continue
            amp = 45.0 * gloss * min(scene.light_level, 1.0) * min(li.power / 8.0, 1.5)
            gy = amp * np.exp(-0.5 * ((np.arange(r0, r1, dtype=np.float32) + 0.5 - vc) / sv) ** 2)
            gx = np.exp(-0.5 * ((np.arange(c0, c1, dtype=np.float32) + 0.5 - uc) / su) ** 2)
            blob = np.outer(gy, gx)
            blob *= mask[r0:r1, c0:c1] == FLOOR
            sub = img[r0:r1, c0:c1]
            cv2.add(sub, cv2.merge([blob.astype(np.uint8)] * 3), dst=sub)


def _retint(tex: np.ndarray, rgb: tuple[float, float, float]) -> None:
    """Scale a float texture in place so that its mean colour is ``rgb`` (clipped to 0..1)."""
    mean = tex.reshape(-1, 3).mean(axis=0)
    tex *= np.asarray(rgb, np.float32) / np.maximum(mean, 1e-3)
    np.clip(tex, 0.0, 1.0, out=tex)


def _corners(lo, hi) -> list[list[float]]:
    """The 8 corners of a box; corner ``i`` takes ``hi`` on axis ``k`` when bit ``k`` of ``i`` is set."""
    return [[float(hi[0] if i & 1 else lo[0]), float(hi[1] if i & 2 else lo[1]),
             float(hi[2] if i & 4 else lo[2])] for i in range(8)]


def _band_slice(rect: tuple[int, int, int, int] | None, r0: int, r1: int) -> tuple[slice, slice] | None:
    """The part of a screen rectangle inside image rows ``r0:r1``, as band-local slices."""
    if rect is None:
        return None
    a, b = max(rect[0], r0), min(rect[1], r1)
    if b <= a:
        return None
    return slice(a - r0, b - r0), slice(rect[2], rect[3])


_BOX_EDGES = np.array([(a, b) for a in range(8) for b in range(8)
                       if a < b and bin(a ^ b).count("1") == 1])


def render(scene: Scene, camera_pose: Pose, size: tuple[int, int] = (640, 480), *,
           frame_index: int = 0, hfov_deg: float = HFOV_DEG,
           noise: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render one frame: ``(rgb uint8 (H, W, 3), mask uint8 (H, W), depth float32 (H, W))``.

    ``mask`` holds 0 wall, 1 floor, 2 ceiling, 3 object at every pixel centre; ``depth`` is the
    hit's distance along the optical axis in metres.  Renderers are cached on the scene per size.
    """
    key = f"renderer {int(size[0])}x{int(size[1])} {float(hfov_deg)!r} {bool(noise)}"
    r = scene._cache.get(key)
    if r is None:
        r = Renderer(scene, size, hfov_deg=hfov_deg, noise=noise)
        scene._cache[key] = r
    return r.render(camera_pose, frame_index=frame_index)
