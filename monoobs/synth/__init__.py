"""Synthetic indoor video with exact per-pixel labels: training, demo and benchmark data.

A scene (:mod:`~monoobs.synth.scene`) is a box-shaped corridor or room with recesses, procedural
textures (:mod:`~monoobs.synth.textures`), ceiling lights and obstacles; a camera
(:mod:`~monoobs.synth.camera`) walks through it on a wobbly chair at 25 fps; the renderer
(:mod:`~monoobs.synth.render`) ray-casts every pixel at once, so each pixel's class (wall, floor,
ceiling, object) is known by construction; :func:`generate` writes it all as a labelled set.
See ``docs/synth.md``.

>>> from monoobs.synth import generate
>>> manifest = generate("out/corridor-0", frames=250, seed=0)  # doctest: +SKIP
"""

from monoobs.synth.camera import HFOV_DEG, Intrinsics, Pose, camera_path, loop_point
from monoobs.synth.generate import (
    MANIFEST,
    Manifest,
    generate,
    is_synth_set,
    sample_indices,
    validate,
)
from monoobs.synth.randomise import (
    DEFAULT_PRESET,
    PRESETS,
    CameraEffects,
    Look,
    Randomisation,
    randomise_scene,
    sample_look,
)
from monoobs.synth.render import Renderer, compile_scene, render
from monoobs.synth.scene import (
    SCENE_KINDS,
    Box,
    Cylinder,
    Light,
    Opening,
    PathSpec,
    Scene,
    WallItem,
    make_scene,
)
from monoobs.synth.sheet import contact_sheet, overlay, save_contact_sheet

__all__ = [
    "DEFAULT_PRESET", "PRESETS", "CameraEffects", "Look", "Randomisation", "randomise_scene",
    "sample_look",
    "HFOV_DEG", "MANIFEST", "SCENE_KINDS", "Box", "Cylinder", "Intrinsics", "Light", "Manifest",
    "Opening", "PathSpec", "Pose", "Renderer", "Scene", "WallItem", "camera_path", "compile_scene",
    "contact_sheet", "generate", "is_synth_set", "loop_point", "make_scene", "overlay", "render",
    "sample_indices", "save_contact_sheet", "validate",
]
