"""Write a synthetic labelled set: a video, its sampled frames and masks, and a manifest."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from monoobs.evaluate import DEFAULT_EVERY
from monoobs.labels import LABEL_NAMES
from monoobs.synth.camera import HFOV_DEG, camera_path
from monoobs.synth.randomise import (
    PRESETS,
    CameraEffects,
    Randomisation,
    randomise_scene,
    sample_look,
)
from monoobs.synth.render import Renderer
from monoobs.synth.scene import SCENE_KINDS, make_scene
from monoobs.video import write_video

GENERATOR = "monoobs.synth"
FORMAT_VERSION = 2  # 2: buildings; props with print, seams and worn edges
MIN_SIZE = 80  # one 80x80 grid cell
MAX_SIZE = 4096
#: the longest video (11 hours at 25 fps): the camera path is planned for all frames up front
MAX_FRAMES = 1_000_000
MANIFEST = "manifest.json"
PREV_RULE = ("prev/STEM.png is frame index-1 of the video; for index 0 it is the camera one "
             "step (1/fps) earlier on the same walk, rendered but not in the video")


@dataclass
class Manifest:
    """What a synthetic set holds and how it was made (``OUT/manifest.json``)."""

    seed: int
    scene: str
    frames: int
    every: int
    fps: float
    size: tuple[int, int]
    indices: list[int]
    all_masks: bool = False
    video: str = "video.mp4"
    generator: str = GENERATOR
    format_version: int = FORMAT_VERSION
    hfov_deg: float = HFOV_DEG
    intrinsics: dict[str, float] = field(default_factory=dict)
    labels: dict[str, str] = field(default_factory=lambda: {str(k): v for k, v in LABEL_NAMES.items()})
    prev: str = PREV_RULE
    poses: dict[str, dict[str, Any]] = field(default_factory=dict)
    scene_params: dict[str, Any] = field(default_factory=dict)
    building: int | None = None
    #: ``{"spec": Randomisation.to_dict(), "look": Look.to_dict()}``; ``None``: not randomised
    #: (then absent from manifest.json, which stays as it was before randomisation existed)
    randomisation: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        # JSON-normal form, so that a loaded manifest equals the one generate() returned
        self.size = (int(self.size[0]), int(self.size[1]))
        self.scene_params = json.loads(json.dumps(self.scene_params))
        self.poses = json.loads(json.dumps(self.poses))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["size"] = list(self.size)
        if d["randomisation"] is None:
            del d["randomisation"]
        return d

    def save(self, path: str | os.PathLike[str]) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=1, sort_keys=True) + "\n")

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Manifest:
        """Read ``manifest.json`` (a file, or the set's folder); ``ValueError`` if it is not one."""
        p = Path(path)
        if p.is_dir():
            p = p / MANIFEST
        try:
            d = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"{p}: not a readable manifest ({exc})") from None
        if not isinstance(d, dict) or d.get("generator") != GENERATOR:
            raise ValueError(f"{p}: not a {GENERATOR} manifest")
        names = {f for f in cls.__dataclass_fields__}
        kw = {k: v for k, v in d.items() if k in names}
        kw["size"] = tuple(kw["size"])
        return cls(**kw)


def is_synth_set(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a folder written by :func:`generate` (it holds our manifest)."""
    try:
        Manifest.load(path)
    except (ValueError, KeyError, TypeError):
        return False
    return True


def texel_density_for(size: tuple[int, int]) -> float:
    """Texture texels per metre for a frame size: 128 at 640 px wide, in proportion, 32..192.

    Small frames need no fine texture (and build their scene 16x faster at 160 px).
    """
    return float(min(max(round(128 * int(size[0]) / 640), 32), 192))


def sample_indices(frames: int, every: int) -> list[int]:
    """The sampled frame indices ``0, every, 2*every, ... < frames``."""
    return list(range(0, frames, every))


def validate(frames: int, every: int, size: tuple[int, int], scene: str, fps: float) -> None:
    """Raise ``ValueError`` with one clear line for a bad parameter."""
    if int(frames) != frames or not 1 <= frames <= MAX_FRAMES:
        raise ValueError(f"frames must be an integer in 1..{MAX_FRAMES:,}, got {frames!r}")
    if int(every) != every or every < 1:
        raise ValueError(f"every must be an integer >= 1, got {every!r}")
    try:
        w, h = (int(v) for v in size)
    except (TypeError, ValueError):
        raise ValueError(f"size must be (width, height), got {size!r}") from None
    if not (MIN_SIZE <= w <= MAX_SIZE and MIN_SIZE <= h <= MAX_SIZE):
        raise ValueError(f"size {w}x{h} out of range: width and height must be {MIN_SIZE}..{MAX_SIZE}")
    if w % 2 or h % 2:
        raise ValueError(f"size {w}x{h}: width and height must be even (the video codec needs it)")
    if scene not in SCENE_KINDS:
        raise ValueError(f"unknown scene {scene!r}; expected one of {list(SCENE_KINDS)}")
    if not (0 < float(fps) <= 240):
        raise ValueError(f"fps must be in (0, 240], got {fps!r}")


def _imwrite(path: Path, img: np.ndarray) -> None:
    bgr = cv2.cvtColor(img, cv2.COLOR_RGB2BGR) if img.ndim == 3 else img
    if not cv2.imwrite(str(path), bgr):
        raise OSError(f"{path}: could not write the image")


def check_target(out: Path) -> None:
    """Raise ``FileExistsError`` unless ``out`` is absent, an empty folder or a synthetic set."""
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not is_synth_set(out):
        raise FileExistsError(f"{out}: folder exists, is not empty and is not a synthetic set; "
                              "choose another OUT")


def generate(out_dir: str | os.PathLike[str], *, frames: int = 250, seed: int = 0,
             size: tuple[int, int] = (640, 480), every: int = DEFAULT_EVERY, scene: str = "corridor",
             fps: float = 25.0, all_masks: bool = False, building: int | None = None,
             randomisation: Randomisation | str | None = None,
             progress: Callable[[int, int], None] | None = None) -> Manifest:
    """Render a synthetic indoor video with exact labels into ``out_dir``.

    Writes ``video.mp4`` (all frames, mp4v: lossy), ``images/{index:06d}.png`` (the lossless
    render of each sampled frame ``0, every, ...``), ``prev/{index:06d}.png`` (the frame before
    it, see :data:`PREV_RULE`), ``masks/{index:06d}.png`` (uint8: 0 wall, 1 floor, 2 ceiling,
    3 object), ``all_masks/{index:06d}.png`` for every frame when ``all_masks``, and
    ``manifest.json``.  The folder appears atomically: everything is rendered into a temporary
    folder beside it and renamed on success; an existing earlier synthetic set is replaced.

    Parameters
    ----------
    out_dir : path
        Must not exist, be empty, or hold an earlier synthetic set.
    frames, seed, size, every, scene, fps, all_masks
        Length, the seed (scene, walk and noise), (width, height), the sampling step, the
        scene kind (``"corridor"`` or ``"room"``), frame rate, whether to write every mask.
    building : int, optional
        The building's seed: sets made with the same ``building`` share wall, floor and
        ceiling materials and colours (see :func:`monoobs.synth.scene.make_scene`).
    randomisation : Randomisation or str, optional
        Domain randomisation, or the name of one of ``PRESETS`` (``"home"``, ...) (:mod:`monoobs.synth.randomise`): one look drawn from its ranges
        for this video (seeded by ``seed``), applied to the scene, the camera and every frame;
        the masks stay exact.  ``None`` (default): the frames are exactly as without it.
        With ``building``, the building's palette is kept (the props' materials, the clutter,
        the window, the camera and the photometric effects still vary).
    progress : callable, optional
        ``progress(done, total)`` after each rendered frame.

    Returns
    -------
    Manifest

    Raises
    ------
    ValueError
        For a bad parameter.
    FileExistsError
        When ``out_dir`` is a file or a non-empty folder that is not a synthetic set.
    """
    validate(frames, every, size, scene, fps)
    frames, every, seed = int(frames), int(every), int(seed)
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    if building is not None and (int(building) != building or building < 0):
        raise ValueError(f"building must be an integer >= 0, got {building!r}")
    if isinstance(randomisation, str):
        if randomisation not in PRESETS:
            raise ValueError(f"unknown randomisation preset {randomisation!r}; expected one of "
                             f"{', '.join(PRESETS)}")
        randomisation = PRESETS[randomisation]
    if randomisation is not None and not isinstance(randomisation, Randomisation):
        raise ValueError("randomisation must be a Randomisation or a preset name, got "
                         f"{type(randomisation).__name__}")
    w, h = (int(v) for v in size)
    out = Path(out_dir)
    check_target(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    try:
        manifest = _render_set(tmp, frames, seed, (w, h), every, scene, float(fps), all_masks, progress,
                               None if building is None else int(building), randomisation)
        _swap_in(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return manifest


def _swap_in(tmp: Path, out: Path) -> None:
    if out.exists():
        check_target(out)  # still ours (or empty) at the end
        trash = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
        os.rename(out, trash / "old")
        os.rename(tmp, out)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        os.rename(tmp, out)


def _render_set(root: Path, frames: int, seed: int, size: tuple[int, int], every: int, kind: str,
                fps: float, all_masks: bool,
                progress: Callable[[int, int], None] | None,
                building: int | None = None,
                randomisation: Randomisation | None = None) -> Manifest:
    for sub in ("images", "prev", "masks") + (("all_masks",) if all_masks else ()):
        (root / sub).mkdir()
    scene = make_scene(seed, kind, building=building)
    effects: CameraEffects | None = None
    pitch: float | None = None
    record: dict[str, Any] | None = None
    if randomisation is not None:
        look = sample_look(randomisation, seed)
        scene = randomise_scene(scene, look, seed, keep_palette=building is not None)
        effects = CameraEffects(look, size, seed)
        pitch = look.pitch_deg
        record = {"spec": randomisation.to_dict(), "look": look.to_dict()}
    scene.texel_density = texel_density_for(size)
    renderer = Renderer(scene, size, noise=effects is None)
    # poses[i + 1] is frame i
    poses = camera_path(scene, frames + 1, fps, seed, start=-1, pitch_deg=pitch)

    def frame(i: int) -> tuple[np.ndarray, np.ndarray]:
        rgb, mask, _ = renderer.render(poses[i + 1], frame_index=i)
        return (rgb if effects is None else effects.apply(rgb, i)), mask
    indices = sample_indices(frames, every)
    wanted = set(indices)

    def stream() -> Iterator[np.ndarray]:
        prev: np.ndarray | None = None
        for i in range(frames):
            rgb, mask = frame(i)
            stem = f"{i:06d}.png"
            if i in wanted:
                if prev is None:
                    prev = frame(-1)[0]
                _imwrite(root / "images" / stem, rgb)
                _imwrite(root / "prev" / stem, prev)
                _imwrite(root / "masks" / stem, mask)
            if all_masks:
                _imwrite(root / "all_masks" / stem, mask)
            prev = rgb
            yield rgb
            if progress is not None:
                progress(i + 1, frames)

    n = write_video(root / "video.mp4", stream(), fps=fps)
    if n != frames:
        raise OSError(f"{root / 'video.mp4'}: wrote {n} of {frames} frames")
    K = renderer.K
    manifest = Manifest(
        seed=seed, scene=kind, frames=frames, every=every, fps=fps, size=size, indices=indices,
        all_masks=bool(all_masks),
        intrinsics={"f": K.f, "cx": K.cx, "cy": K.cy},
        poses={str(i): poses[i + 1].to_dict() for i in indices},
        scene_params=scene.describe(),
        building=building,
        randomisation=record,
    )
    manifest.save(root / MANIFEST)
    return manifest
