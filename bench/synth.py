"""Benchmark: how fast ``monoobs.synth.generate`` writes video (frames/s, s per minute of video).

Run ``.venv/bin/python bench/synth.py [--frames 1500] [--size 640x480] [--scene corridor]
[--threads 1] [--randomise home] [--sheet PNG] [--sheet-videos 12]``.  Prints the scene build
time, the render-only rate and the full ``generate`` rate (render + PNGs + mp4 encoding), first
without and then with domain randomisation (``--randomise PRESET``, the same seed, in the same
run, so the two are comparable; ``--randomise none`` skips it); no assertions.  ``--threads 1``
pins OpenCV to one thread (numpy is single-threaded here), the "one core" figure of the issue.
``--sheet PNG`` also writes a contact sheet of randomised frames (two of each of
``--sheet-videos`` videos, corridors and rooms alternating, each over its mask) for looking.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cv2  # noqa: E402

from monoobs.synth import (  # noqa: E402
    PRESETS,
    CameraEffects,
    Randomisation,
    Renderer,
    camera_path,
    generate,
    make_scene,
    randomise_scene,
    sample_look,
    save_contact_sheet,
)
from monoobs.synth.generate import texel_density_for  # noqa: E402


def render_rate(scene_kind: str, seed: int, size: tuple[int, int], n: int,
                spec: Randomisation | None) -> str:
    """Build one scene and render ``n`` frames of its walk; a line with the times."""
    w, h = size
    t0, c0 = time.perf_counter(), time.process_time()
    scene = make_scene(seed, scene_kind, texel_density=texel_density_for(size))
    effects, pitch = None, None
    if spec is not None:
        look = sample_look(spec, seed)
        scene = randomise_scene(scene, look, seed)
        effects, pitch = CameraEffects(look, size, seed), look.pitch_deg
    renderer = Renderer(scene, (w, h), noise=effects is None)
    build = time.process_time() - c0
    build_wall = time.perf_counter() - t0
    poses = camera_path(scene, n, 25.0, seed, pitch_deg=pitch)
    t_render = t_fx = 0.0
    for i, p in enumerate(poses):
        c = time.process_time()
        rgb = renderer.render(p, frame_index=i)[0]
        c2 = time.process_time()
        if effects is not None:
            effects.apply(rgb, i)
        t_render += c2 - c
        t_fx += time.process_time() - c2
    label = "plain" if spec is None else "randomised"
    return (f"{label:>10}: scene build {build_wall:.2f} s wall ({build:.2f} s CPU), "
            f"{len({o.group for o in scene.obstacles})} obstacles / {len(scene.obstacles)} parts; "
            f"render {1000 * t_render / n:.1f} ms CPU/frame + camera effects {1000 * t_fx / n:.1f} ms "
            f"= {1000 * (t_render + t_fx) / n:.1f} ms CPU/frame")


def randomised_sheet(path: str, spec: Randomisation, videos: int, size: tuple[int, int],
                     frames: int = 60) -> Path:
    """Contact sheet: frames 0 and ``frames - 10`` of ``videos`` randomised videos (seeds 1..)."""
    tmp = Path(tempfile.mkdtemp(prefix="synth-sheet-"))
    try:
        sheet = tmp / "sheet"
        for sub in ("images", "masks"):
            (sheet / sub).mkdir(parents=True)
        for v in range(videos):
            kind = "corridor" if v % 2 else "room"
            out = tmp / f"v{v}"
            generate(out, frames=frames, seed=v + 1, size=size, every=frames - 10, scene=kind,
                     randomisation=spec)
            for img in sorted((out / "images").iterdir()):
                stem = f"{v + 1:03d}{kind[0]}{img.stem[-3:]}"
                shutil.copy(img, sheet / "images" / f"{stem}.png")
                shutil.copy(out / "masks" / img.name, sheet / "masks" / f"{stem}.png")
        return save_contact_sheet(sheet, path, cols=6, tile_width=320, max_frames=2 * videos)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1500)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--scene", default="corridor", choices=("corridor", "room"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--every", type=int, default=50)
    ap.add_argument("--threads", type=int, default=1, help="OpenCV threads (0: OpenCV's default)")
    ap.add_argument("--render-frames", type=int, default=300, help="frames for the render-only figure")
    ap.add_argument("--randomise", default="home", metavar="PRESET",
                    help=f"randomisation preset to compare with ({', '.join(PRESETS)}, or none)")
    ap.add_argument("--sheet", default=None, metavar="PNG",
                    help="also save a contact sheet of randomised frames (put it outside the repo)")
    ap.add_argument("--sheet-videos", type=int, default=12, help="videos in the contact sheet")
    ap.add_argument("--no-generate", action="store_true", help="skip the full generate runs")
    args = ap.parse_args(argv)
    if args.threads:
        cv2.setNumThreads(args.threads)
    w, h = (int(v) for v in args.size.lower().split("x"))
    print(f"monoobs.synth benchmark: {args.scene}, seed {args.seed}, {w}x{h}, "
          f"OpenCV threads {cv2.getNumThreads()}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}")

    spec = None if args.randomise == "none" else PRESETS[args.randomise]
    for sp in (None, spec) if spec is not None else (None,):
        print(render_rate(args.scene, args.seed, (w, h), args.render_frames, sp), flush=True)
    if not args.no_generate:
        for sp in (None, spec) if spec is not None else (None,):
            tmp = Path(tempfile.mkdtemp(prefix="synth-bench-"))
            try:
                t0, c0 = time.perf_counter(), time.process_time()
                generate(tmp / "set", frames=args.frames, seed=args.seed, size=(w, h),
                         every=args.every, scene=args.scene, randomisation=sp)
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
            fps = args.frames / wall
            label = "plain" if sp is None else f"randomised ({args.randomise})"
            print(f"generate {label}, {args.frames} frames (render + PNGs every {args.every} + mp4): "
                  f"{wall:.1f} s wall, {cpu:.1f} s CPU -> {fps:.1f} frames/s; {1500 / fps:.1f} s per "
                  f"minute of 25-fps video, {1500 * cpu / args.frames:.1f} s CPU per minute", flush=True)
    if args.sheet:
        print(f"contact sheet: {randomised_sheet(args.sheet, spec or PRESETS['home'], args.sheet_videos, (w, h))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
