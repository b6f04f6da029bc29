"""Procedural surface textures (albedo images) for the synthetic scenes.

Every texture is a float32 RGB image ``(h, w, 3)`` in ``[0, 1]`` generated from a
``numpy.random.Generator`` and a texel density (texels per metre), so that a pattern has a
physical size (a 30 cm floor tile is 30 cm at any density).  Only IEEE basic arithmetic,
``cv2.resize`` and a few smooth functions are used; nothing depends on wall-clock or hash order.

Wall materials: ``paint``, ``wallpaper``, ``blocks`` (painted cinder block), ``wall_tiles``.
Floor: ``floor_tiles``, ``carpet``, ``wood``, ``linoleum``.  Ceiling: ``acoustic``, ``paint``.
Objects: ``cardboard``, ``wood``, ``plastic``, ``fabric``, ``metal``, ``paint`` (the hard case:
an object painted like the wall).  Object albedos are drawn from the same brightness range as
wall albedos, so brightness alone cannot separate the classes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

Texture = np.ndarray

#: brightness (luminance of the albedo) range shared by wall and object materials
ALBEDO_RANGE = (0.32, 0.86)


class SplitRng:
    """A ``Generator`` stand-in that draws scalars from one stream and arrays from another.

    A texture function draws its parameters (luminance, hue, period, contrast, which pattern)
    as scalars and its noise as arrays.  Scenes of one building pass the building's generator as
    ``params`` and their own as ``arrays``: the same paint, wallpaper or tiles in every scene,
    each wall with its own blotches, grain and tile tones (not the same pixels everywhere).
    """

    def __init__(self, params: np.random.Generator, arrays: np.random.Generator) -> None:
        self.params, self.arrays = params, arrays

    def _pick(self, size: Any) -> np.random.Generator:
        return self.params if size is None else self.arrays

    def random(self, size: Any = None, dtype: Any = np.float64) -> Any:
        return self._pick(size).random(size, dtype=dtype)

    def standard_normal(self, size: Any = None, dtype: Any = np.float64) -> Any:
        return self._pick(size).standard_normal(size, dtype=dtype)

    def integers(self, low: Any, high: Any = None, size: Any = None) -> Any:
        return self._pick(size).integers(low, high, size=size)

    def choice(self, a: Any, size: Any = None, p: Any = None) -> Any:
        return self._pick(size).choice(a, size=size, p=p)


def noise(rng: np.random.Generator, h: int, w: int, cell_px: float) -> np.ndarray:
    """Smooth value noise in ``[0, 1]``, shape ``(h, w)``, with features about ``cell_px`` wide."""
    cell_px = max(float(cell_px), 1.0)
    gh = max(int(np.ceil(h / cell_px)) + 2, 2)
    gw = max(int(np.ceil(w / cell_px)) + 2, 2)
    grid = rng.random((gh, gw), dtype=np.float32)
    big = cv2.resize(grid, (int(gw * cell_px), int(gh * cell_px)), interpolation=cv2.INTER_CUBIC)
    return np.clip(big[:h, :w], 0.0, 1.0)


def fbm(rng: np.random.Generator, h: int, w: int, cell_px: float, octaves: int = 4,
        gain: float = 0.5) -> np.ndarray:
    """Fractal noise (sum of octaves), zero mean, roughly unit range, shape ``(h, w)``."""
    out = np.zeros((h, w), np.float32)
    amp, total = 1.0, 0.0
    for _ in range(octaves):
        if cell_px < 1.0:
            out += amp * (rng.random((h, w), dtype=np.float32) - 0.5)
        else:
            out += amp * (noise(rng, h, w, cell_px) - 0.5)
        total += amp
        amp *= gain
        cell_px /= 2.0
    return out / total


def _colour(rng: np.random.Generator, lum: float, sat: float = 0.12) -> np.ndarray:
    """A random RGB colour with luminance about ``lum`` and saturation about ``sat``."""
    hue = rng.random() * 2 * np.pi
    c = np.array([np.cos(hue), np.cos(hue - 2.094), np.cos(hue + 2.094)], np.float32)
    rgb = lum * (1.0 + sat * c)
    return np.clip(rgb, 0.0, 1.0).astype(np.float32)


def _tint(gray: np.ndarray, rgb: np.ndarray) -> np.ndarray:
    out = gray.astype(np.float32, copy=False)[..., None] * (rgb / max(float(rgb.mean()), 1e-3)).astype(np.float32)
    np.clip(out, 0.0, 1.0, out=out)
    return out


def _lum(rng: np.random.Generator, lo: float | None = None, hi: float | None = None) -> float:
    lo = ALBEDO_RANGE[0] if lo is None else lo
    hi = ALBEDO_RANGE[1] if hi is None else hi
    return float(lo + (hi - lo) * rng.random())


def _grid_lines(coord: np.ndarray, period: float, width: float) -> np.ndarray:
    """1 on lines of ``width`` (same unit as ``coord``) every ``period``, soft-edged, else 0."""
    d = np.abs(((coord + width / 2) % period) - width / 2)
    return np.clip(1.0 - (d - width / 2) / 0.8, 0.0, 1.0).astype(np.float32)


def _coords(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    return xx, yy


# -- wall materials ---------------------------------------------------------------------------
def paint(rng: np.random.Generator, h: int, w: int, dens: float) -> Texture:
    """Matt paint: a pale colour, low-frequency blotches, roller streaks and fine grain."""
    base = _colour(rng, _lum(rng, 0.5, 0.86), sat=0.10 * rng.random())
    g = 1.0 + 0.06 * fbm(rng, h, w, 0.8 * dens, 3) + 0.05 * fbm(rng, h, w, 0.01 * dens, 2)
    streak = noise(rng, 1, w, 0.05 * dens)[0]
    g = g + 0.025 * (streak[None, :] - 0.5)
    return _tint(g * float(base.mean()), base)


def wallpaper(rng: np.random.Generator, h: int, w: int, dens: float) -> Texture:
    """Wallpaper: vertical stripes or a diamond lattice in two tones, with paper grain."""
    lum = _lum(rng, 0.45, 0.85)
    base = _colour(rng, lum, 0.2 * rng.random())
    xx, yy = _coords(h, w)
    period = (0.05 + 0.15 * rng.random()) * dens
    if rng.random() < 0.5:
        pat = 0.5 + 0.5 * np.sin(2 * np.pi * xx / period)
    else:
        pat = (np.abs(np.sin(np.pi * (xx + yy) / period)) * np.abs(np.sin(np.pi * (xx - yy) / period)))
    contrast = 0.08 + 0.18 * rng.random()
    g = lum * (1.0 - contrast * pat + 0.04 * fbm(rng, h, w, 0.01 * dens, 2))
    return _tint(g.astype(np.float32), base)


def blocks(rng: np.random.Generator, h: int, w: int, dens: float) -> Texture:
    """Painted cinder block (running bond 40 x 20 cm), mortar grooves, pitted surface."""
    lum = _lum(rng, 0.5, 0.85)
    base = _colour(rng, lum, 0.08 * rng.random())
    xx, yy = _coords(h, w)
    bw, bh = 0.4 * dens, 0.2 * dens
    row = np.floor(yy / bh)
    xs = xx + (row % 2) * bw / 2
    mortar = np.maximum(_grid_lines(yy, bh, 0.012 * dens), _grid_lines(xs, bw, 0.012 * dens))
    pits = fbm(rng, h, w, 0.006 * dens, 2)
    g = lum * (1.0 + 0.07 * pits + 0.04 * fbm(rng, h, w, 0.6 * dens, 2) - 0.18 * mortar)
    return _tint(g.astype(np.float32), base)


def wall_tiles(rng: np.random.Generator, h: int, w: int, dens: float) -> Texture:
    """Glazed wall tiles (10-25 cm squares) with per-tile tone and grout lines."""
    lum = _lum(rng, 0.5, 0.85)
    base = _colour(rng, lum, 0.15 * rng.random())
    return _tint(_tiles_gray(rng, h, w, dens, (0.1 + 0.15 * rng.random()) * dens, lum, 0.04), base)


def _tiles_gray(rng: np.random.Generator, h: int, w: int, dens: float, size: float, lum: float,
                var: float, checker: float = 0.0) -> np.ndarray:
    xx, yy = _coords(h, w)
    ix = np.floor(xx / size).astype(np.int64)
    iy = np.floor(yy / size).astype(np.int64)
    nx, ny = int(ix.max()) + 1, int(iy.max()) + 1
    tone = 1.0 + var * rng.standard_normal((ny, nx)).astype(np.float32)
    if checker:
        tone = tone * (1.0 - checker * (np.add.outer(np.arange(ny), np.arange(nx)) % 2))
    t = tone[iy, ix]
    grout = np.maximum(_grid_lines(xx, size, 0.006 * dens + 1), _grid_lines(yy, size, 0.006 * dens + 1))
    g = lum * (t * (1.0 + 0.05 * fbm(rng, h, w, 0.05 * dens, 3)) * (1 - 0.25 * grout))
    return g.astype(np.float32)


# -- floor materials --------------------------------------------------------------------------
def floor_tiles(rng: np.random.Generator, h: int, w: int, dens: float) -> Texture:
    """Vinyl composition floor tiles (30 cm), speckled, sometimes in a checker of two tones."""
    lum = _lum(rng, 0.35, 0.8)
    base = _colour(rng, lum, 0.15 * rng.random())
    checker = 0.25 * rng.random() if rng.random() < 0.4 else 0.0
    g = _tiles_gray(rng, h, w, dens, 0.3 * dens, lum, 0.03, checker)
    speck = rng.random((h, w), dtype=np.float32)
    g = g * (1.0 - 0.12 * (speck > 0.93) + 0.06 * (speck < 0.04))
    return _tint(g, base)


def carpet(rng: np.random.Generator, h: int, w: int, dens: float) -> Texture:
    """Carpet: dense pile noise, darker and more saturated, with faint wear patches."""
    lum = _lum(rng, 0.25, 0.6)
    base = _colour(rng, lum, 0.1 + 0.3 * rng.random())
    pile = cv2.GaussianBlur(rng.random((h, w), dtype=np.float32) - 0.5, (0, 0), 0.7)
    g = lum * (1.0 + 0.35 * pile + 0.08 * fbm(rng, h, w, 0.5 * dens, 3))
    return _tint(g.astype(np.float32), base)


def wood(rng: np.random.Generator, h: int, w: int, dens: float, *, along_x: bool = True) -> Texture:
    """Wooden planks (10-20 cm wide) with grain, knots and per-plank tone."""
    lum = _lum(rng, 0.35, 0.7)
    base = np.array([lum * 1.25, lum * 1.0, lum * 0.7], np.float32)
    xx, yy = _coords(h, w)
    if not along_x:
        xx, yy = yy, xx
    pw = (0.1 + 0.1 * rng.random()) * dens
    plank = np.floor(yy / pw)
    n_planks = int(plank.max()) + 2
    tone = 1.0 + 0.12 * rng.standard_normal(n_planks).astype(np.float32)
    shift = rng.random(n_planks).astype(np.float32) * 1000
    p = plank.astype(np.int64)
    warp = 6.0 * fbm(rng, h, w, 0.3 * dens, 2)
    grain = np.sin((yy + warp * pw / 4 + shift[p] * 0.1) * (2 * np.pi / (0.008 * dens + 2)))
    seams = _grid_lines(yy, pw, 1.5)
    ends = _grid_lines(xx + shift[p] * dens, (1.2 + 0.6 * rng.random()) * dens, 1.5)
    g = lum * tone[p] * (1.0 + 0.07 * grain + 0.05 * fbm(rng, h, w, 0.05 * dens, 2))
    g = g * (1.0 - 0.3 * np.maximum(seams, ends))
    return _tint(g.astype(np.float32), base)


def linoleum(rng: np.random.Generator, h: int, w: int, dens: float) -> Texture:
    """Sheet linoleum: mottled, low contrast."""
    lum = _lum(rng, 0.35, 0.75)
    base = _colour(rng, lum, 0.2 * rng.random())
    g = lum * (1.0 + 0.10 * fbm(rng, h, w, 0.08 * dens, 4) + 0.05 * fbm(rng, h, w, 1.0 * dens, 2))
    return _tint(g.astype(np.float32), base)


# -- ceiling materials ------------------------------------------------------------------------
def acoustic(rng: np.random.Generator, h: int, w: int, dens: float) -> Texture:
    """Suspended acoustic ceiling tiles (60 cm) with fissures and a metal grid."""
    lum = _lum(rng, 0.6, 0.85)
    base = _colour(rng, lum, 0.03)
    xx, yy = _coords(h, w)
    size = 0.6 * dens
    grid = np.maximum(_grid_lines(xx, size, 0.02 * dens), _grid_lines(yy, size, 0.02 * dens))
    fiss = fbm(rng, h, w, 0.01 * dens, 2)
    g = lum * (1.0 + 0.10 * fiss + 0.03 * fbm(rng, h, w, 0.6 * dens, 2)) * (1 - 0.15 * grid)
    return _tint(g.astype(np.float32), base)


# -- object materials -------------------------------------------------------------------------
def _labels(rng: np.random.Generator, g: np.ndarray, dens: float, n_max: int) -> np.ndarray:
    """Stick up to ``n_max`` labels / stickers / printed panels (with text-like bars) on ``g``.

    Real props carry print, stickers and shipping labels: detail of their own, at other
    luminances than the surface, which walls do not have.
    """
    h, w = g.shape
    for _ in range(int(rng.integers(0, n_max + 1))):
        lh = int((0.06 + 0.16 * rng.random()) * dens)
        lw = int((0.08 + 0.22 * rng.random()) * dens)
        if lh < 3 or lw < 3 or lh >= h or lw >= w:
            continue
        y0, x0 = int(rng.integers(0, h - lh)), int(rng.integers(0, w - lw))
        lum = float(0.15 + 0.8 * rng.random())
        g[y0:y0 + lh, x0:x0 + lw] = lum
        ink = 0.1 if lum > 0.5 else 0.85
        for k in range(int(rng.integers(1, 5))):
            by = y0 + 1 + int((k + 0.5) * lh / 5)
            bw = int(lw * (0.3 + 0.6 * rng.random()))
            g[by:by + max(lh // 10, 1), x0 + 1:x0 + 1 + bw] = ink
    return g


def cardboard(rng: np.random.Generator, h: int, w: int, dens: float) -> Texture:
    """Corrugated cardboard: tan, fibrous, with a strip of packing tape."""
    lum = _lum(rng, 0.35, 0.75)
    base = np.array([lum * 1.2, lum * 1.0, lum * 0.72], np.float32)
    xx, yy = _coords(h, w)
    flutes = 0.5 + 0.5 * np.sin(2 * np.pi * xx / (0.008 * dens + 1.5))
    g = lum * (1.0 + 0.05 * flutes + 0.08 * fbm(rng, h, w, 0.03 * dens, 3))
    tape_y = (0.3 + 0.4 * rng.random()) * h
    tape = np.abs(yy - tape_y) < 0.025 * dens
    g = np.where(tape, g * (1.15 + 0.1 * rng.random()), g)
    g = _labels(rng, g.astype(np.float32), dens, 3)
    return _tint(g.astype(np.float32), base)


def plastic(rng: np.random.Generator, h: int, w: int, dens: float) -> Texture:
    """Moulded plastic: a flat colour of any hue, faint mottling and moulding ribs."""
    lum = _lum(rng)
    base = _colour(rng, lum, 0.1 + 0.4 * rng.random())
    _, yy = _coords(h, w)
    ribs = _grid_lines(yy, (0.05 + 0.1 * rng.random()) * dens, 2.0) if rng.random() < 0.5 else 0.0
    flat = lum * (1.0 + 0.03 * fbm(rng, h, w, 0.2 * dens, 3) - 0.12 * ribs)
    g = _labels(rng, np.broadcast_to(np.asarray(flat, np.float32), (h, w)).copy(), dens, 2)
    return _tint(g, base)


def fabric(rng: np.random.Generator, h: int, w: int, dens: float) -> Texture:
    """Upholstery: a woven pattern and pile noise."""
    lum = _lum(rng, 0.28, 0.7)
    base = _colour(rng, lum, 0.15 + 0.3 * rng.random())
    xx, yy = _coords(h, w)
    p = 0.004 * dens + 1.2
    weave = np.sin(2 * np.pi * xx / p) * np.sin(2 * np.pi * yy / p)
    g = lum * (1.0 + 0.10 * weave + 0.12 * fbm(rng, h, w, 0.02 * dens, 3))
    seams = np.maximum(_grid_lines(xx, (0.2 + 0.2 * rng.random()) * dens, 1.5),
                       _grid_lines(yy, (0.2 + 0.2 * rng.random()) * dens, 1.5))
    g = g * (1.0 - 0.35 * seams)  # stitched panels and piping
    return _tint(g.astype(np.float32), base)


def metal(rng: np.random.Generator, h: int, w: int, dens: float) -> Texture:
    """Brushed or painted sheet metal: horizontal streaks."""
    lum = _lum(rng)
    base = _colour(rng, lum, 0.08 * rng.random())
    streak = cv2.resize(rng.random((h, 1 + w // 64), dtype=np.float32), (w, h),
                        interpolation=cv2.INTER_LINEAR)
    g = lum * (1.0 + 0.08 * (streak - 0.5) + 0.04 * fbm(rng, h, w, 0.3 * dens, 2))
    xx, yy = _coords(h, w)
    period = (0.25 + 0.2 * rng.random()) * dens  # drawer fronts / panel seams
    g = g * (1.0 - 0.45 * _grid_lines(yy, period, 1.5))
    rows = (yy % period > 0.45 * period) & (yy % period < 0.55 * period)
    handles = rows & (np.abs((xx % (0.5 * dens)) - 0.25 * dens) < 0.06 * dens)
    g = np.where(handles, 0.25 * g + 0.6, g)  # a bright handle per drawer
    g = _labels(rng, g.astype(np.float32), dens, 1)
    return _tint(g.astype(np.float32), base)


WALL_MATERIALS: dict[str, Callable[..., Texture]] = {
    "paint": paint, "wallpaper": wallpaper, "blocks": blocks, "wall_tiles": wall_tiles,
}
FLOOR_MATERIALS: dict[str, Callable[..., Texture]] = {
    "floor_tiles": floor_tiles, "carpet": carpet, "wood": wood, "linoleum": linoleum,
}
CEILING_MATERIALS: dict[str, Callable[..., Texture]] = {"acoustic": acoustic, "paint": paint}
OBJECT_MATERIALS: dict[str, Callable[..., Texture]] = {
    "cardboard": cardboard, "wood": wood, "plastic": plastic, "fabric": fabric, "metal": metal,
    "paint": paint,
}
MATERIALS: dict[str, Callable[..., Texture]] = {
    **WALL_MATERIALS, **FLOOR_MATERIALS, **CEILING_MATERIALS, **OBJECT_MATERIALS,
}
#: floors that reflect ceiling lights as specular spots, with their gloss (0..1)
GLOSS: dict[str, float] = {"floor_tiles": 0.8, "linoleum": 1.0, "wood": 0.5, "carpet": 0.0}


def make_texture(material: str, rng: np.random.Generator, h: int, w: int, dens: float) -> Texture:
    """Albedo image of ``material`` (a key of :data:`MATERIALS`), ``(h, w, 3)`` float32."""
    try:
        fn = MATERIALS[material]
    except KeyError:
        raise ValueError(f"unknown material {material!r}; expected one of {sorted(MATERIALS)}") from None
    return fn(rng, max(int(h), 2), max(int(w), 2), float(dens))


# -- wall-mounted things (labelled wall) -------------------------------------------------------
def paint_door(tex: Texture, rng: np.random.Generator, x0: int, x1: int, y0: int, y1: int,
               dens: float) -> None:
    """Paint a door with its frame into ``tex`` (rows grow upward from the floor, in texels)."""
    h, w = tex.shape[:2]
    x0, x1 = max(x0, 0), min(x1, w)
    y0, y1 = max(y0, 0), min(y1, h)
    if x1 - x0 < 4 or y1 - y0 < 4:
        return
    fw = max(int(0.06 * dens), 2)
    frame_c = _colour(rng, _lum(rng, 0.25, 0.8), 0.1)
    tex[y0:y1, x0:x1] = frame_c
    ix0, ix1, iy1 = x0 + fw, x1 - fw, y1 - fw
    if ix1 - ix0 < 2 or iy1 - y0 < 2:
        return
    kind = "wood" if rng.random() < 0.5 else "plastic"
    leaf = make_texture(kind, rng, iy1 - y0, ix1 - ix0, dens)
    tex[y0:iy1, ix0:ix1] = leaf
    # a narrow window pane in the upper half, and a handle
    if rng.random() < 0.5:
        wx0 = ix0 + (ix1 - ix0) // 4
        wx1 = wx0 + max((ix1 - ix0) // 5, 2)
        wy0, wy1 = y0 + (iy1 - y0) // 2, iy1 - int(0.3 * dens)
        if wy1 > wy0:
            tex[wy0:wy1, wx0:wx1] = _colour(rng, 0.25, 0.05)
    hx = ix0 + int(0.08 * dens) if rng.random() < 0.5 else ix1 - int(0.12 * dens)
    hy = y0 + int(1.0 * dens)
    tex[max(hy - 2, 0):hy + 3, max(hx, 0):hx + int(0.06 * dens) + 1] = 0.8


def paint_picture(tex: Texture, rng: np.random.Generator, x0: int, x1: int, y0: int, y1: int,
                  dens: float) -> None:
    """Paint a framed picture, poster or notice board into ``tex``."""
    h, w = tex.shape[:2]
    x0, x1 = max(x0, 0), min(x1, w)
    y0, y1 = max(y0, 0), min(y1, h)
    if x1 - x0 < 6 or y1 - y0 < 6:
        return
    ph, pw = y1 - y0, x1 - x0
    kind = rng.integers(3)
    fw = max(int(0.03 * dens), 1)
    if kind == 0:  # a painting: coloured blobs
        img = np.stack([noise(rng, ph, pw, max(ph, pw) / 4) for _ in range(3)], axis=-1)
        gray = img.mean(axis=-1, keepdims=True)
        img = 0.15 + 0.75 * (gray + 0.45 * (img - gray))  # muted colours, like a print
    elif kind == 1:  # a poster: a colour field with text-like bars
        img = np.broadcast_to(_colour(rng, _lum(rng, 0.4, 0.9), 0.4), (ph, pw, 3)).copy()
        for _ in range(int(rng.integers(3, 9))):
            by = int(rng.integers(0, max(ph - 3, 1)))
            bx = int(rng.integers(0, max(pw // 2, 1)))
            img[by:by + max(ph // 30, 1), bx:bx + int(rng.integers(pw // 4, pw // 2 + 2))] = 0.15
    else:  # a cork notice board with papers
        img = cardboard(rng, ph, pw, dens) * 0.8
        for _ in range(int(rng.integers(2, 7))):
            sx, sy = int(0.21 * dens), int(0.29 * dens)
            px = int(rng.integers(0, max(pw - sx, 1)))
            py = int(rng.integers(0, max(ph - sy, 1)))
            img[py:py + sy, px:px + sx] = 0.85 + 0.1 * rng.random()
    frame = _colour(rng, _lum(rng, 0.15, 0.7), 0.05)
    tex[y0:y1, x0:x1] = frame
    tex[y0 + fw:y1 - fw, x0 + fw:x1 - fw] = img[fw:ph - fw, fw:pw - fw]


def paint_skirting(tex: Texture, rng: np.random.Generator, height: int) -> None:
    """A skirting board along the bottom rows (row 0 is at the floor) of a wall texture."""
    if height <= 0:
        return
    c = _colour(rng, _lum(rng, 0.2, 0.7), 0.05)
    tex[:height] = c * (1.0 + 0.03 * (rng.random((height, tex.shape[1], 1), dtype=np.float32) - 0.5))
