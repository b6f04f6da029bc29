"""Benchmark: how fast ``monoobs.synth.generate`` writes video (frames/s, s per minute of video).

Run ``.venv/bin/python bench/synth.py [--frames 1500] [--size 640x480] [--scene corridor]
[--threads 1]``.  Prints the scene build time, the render-only rate and the full ``generate``
rate (render + PNGs + mp4 encoding); no assertions.  ``--threads 1`` pins OpenCV to one thread
(numpy is single-threaded here), the "one core" figure of the issue.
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
    Renderer,
    camera_path,
    generate,
    make_scene,
    save_contact_sheet,
)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1500)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--scene", default="corridor", choices=("corridor", "room"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--every", type=int, default=50)
    ap.add_argument("--threads", type=int, default=1, help="OpenCV threads (0: OpenCV's default)")
    ap.add_argument("--render-frames", type=int, default=300, help="frames for the render-only figure")
    ap.add_argument("--sheet", default=None, metavar="PNG",
                    help="also save a contact sheet of the generated set (put it in /tmp, not the repo)")
    args = ap.parse_args(argv)
    if args.threads:
        cv2.setNumThreads(args.threads)
    w, h = (int(v) for v in args.size.lower().split("x"))
    print(f"monoobs.synth benchmark: {args.scene}, seed {args.seed}, {w}x{h}, "
          f"OpenCV threads {cv2.getNumThreads()}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}")

    t0, c0 = time.perf_counter(), time.process_time()
    scene = make_scene(args.seed, args.scene)
    renderer = Renderer(scene, (w, h))
    print(f"scene build (layout + textures + light baking): {time.perf_counter() - t0:.2f} s wall, "
          f"{time.process_time() - c0:.2f} s CPU; atlas {renderer.model.atlas.shape}, "
          f"{len(renderer.model.surfaces)} surfaces, {len(scene.obstacles)} obstacle parts")
    poses = camera_path(scene, args.render_frames, 25.0, args.seed)
    t0, c0 = time.perf_counter(), time.process_time()
    for i, p in enumerate(poses):
        renderer.render(p, frame_index=i)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    n = len(poses)
    print(f"render only: {n / wall:.1f} frames/s wall ({1000 * wall / n:.1f} ms/frame), "
          f"{1000 * cpu / n:.1f} ms CPU/frame")

    tmp = Path(tempfile.mkdtemp(prefix="synth-bench-"))
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        generate(tmp / "set", frames=args.frames, seed=args.seed, size=(w, h), every=args.every,
                 scene=args.scene)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if args.sheet:
            print(f"contact sheet: {save_contact_sheet(tmp / 'set', args.sheet, max_frames=32)}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    fps = args.frames / wall
    print(f"generate {args.frames} frames (render + PNGs every {args.every} + mp4): {wall:.1f} s wall, "
          f"{cpu:.1f} s CPU -> {fps:.1f} frames/s; {1500 / fps:.1f} s per minute of 25-fps video "
          f"(1,500 frames), {1500 * cpu / args.frames:.1f} s CPU per minute")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
