"""``monoobs synth OUT``: write a synthetic labelled video set (see ``docs/synth.md``)."""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from monoobs.cli import CLIError
from monoobs.evaluate import DEFAULT_EVERY

_SIZE = re.compile(r"^\s*(\d+)\s*[xX]\s*(\d+)\s*$")


def _int(name: str, value: str, minimum: int) -> int:
    try:
        n = int(value)
    except (TypeError, ValueError):
        raise CLIError(f"--{name} must be an integer, got {value!r}") from None
    if n < minimum:
        raise CLIError(f"--{name} must be >= {minimum}, got {n}")
    return n


def parse_size(value: str) -> tuple[int, int]:
    """``"640x480"`` -> ``(640, 480)``; ``CLIError`` otherwise."""
    m = _SIZE.match(value or "")
    if not m:
        raise CLIError(f"--size must look like 640x480, got {value!r}")
    return int(m.group(1)), int(m.group(2))


def parse_randomisation(preset: str | None, overrides: list[str] | None):
    """``--randomise [PRESET]`` and ``--dr NAME=LO:HI`` -> a ``Randomisation`` or ``None``.

    Parameters
    ----------
    preset : str or None
        A preset name (``monoobs.synth.PRESETS``), ``"none"``, or ``None`` (not given).
    overrides : list of str or None
        ``NAME=LO:HI`` (a range), ``NAME=X`` (a probability, or the range ``X:X``) or
        ``NAME=none`` (camera_height, pitch_deg, exposure: the scene's / renderer's own); any override without a
        preset starts from the default preset.

    Returns
    -------
    Randomisation or None
        ``None``: no randomisation (the frames are exactly as without these options).

    Raises
    ------
    CLIError
        For an unknown preset or parameter, or a bad value.
    """
    from dataclasses import fields

    from monoobs.synth import DEFAULT_PRESET, PRESETS, Randomisation
    from monoobs.synth.randomise import OPTIONAL

    if preset is None and not overrides:
        return None
    if preset == "none":
        if overrides:
            raise CLIError("--dr needs a randomisation; it cannot go with --randomise none")
        return None
    name = DEFAULT_PRESET if preset is None else preset
    if name not in PRESETS:
        raise CLIError(f"--randomise must be one of {', '.join([*PRESETS, 'none'])}, got {name!r}")
    spec = PRESETS[name]
    kinds = {f.name: getattr(spec, f.name) for f in fields(Randomisation)}
    kw: dict[str, object] = {}
    for item in overrides or []:
        key, sep, value = item.partition("=")
        key, value = key.strip().replace("-", "_"), value.strip()
        if not sep or not key or not value:
            raise CLIError(f"--dr must look like NAME=LO:HI or NAME=X, got {item!r}")
        if key not in kinds:
            raise CLIError(f"--dr: unknown parameter {key!r}; expected one of {', '.join(sorted(kinds))}")
        if value.lower() == "none":
            if key not in OPTIONAL:
                raise CLIError(f"--dr {key}: only {', '.join(OPTIONAL)} can be none")
            kw[key] = None
            continue
        try:
            nums = [float(v) for v in value.split(":")]
        except ValueError:
            raise CLIError(f"--dr {key}: not a number or LO:HI range: {value!r}") from None
        if len(nums) > 2:
            raise CLIError(f"--dr {key}: not a number or LO:HI range: {value!r}")
        if isinstance(kinds[key], float):
            if len(nums) != 1:
                raise CLIError(f"--dr {key} takes one number, got {value!r}")
            kw[key] = nums[0]
        else:
            kw[key] = (nums[0], nums[-1])
    try:
        return spec.with_overrides(**kw)
    except ValueError as exc:
        raise CLIError(f"--dr: {exc}") from None


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "synth",
        help="render a synthetic indoor video with exact wall/floor/ceiling/object labels",
        description="Render a synthetic corridor or room video with exact labels into OUT: "
                    "video.mp4, images/ + prev/ + masks/ for every K-th frame (the labelled-set "
                    "layout read by features, train and evaluate) and manifest.json.",
    )
    p.add_argument("out", metavar="OUT", help="output folder (new, empty, or an earlier synth set)")
    p.add_argument("--frames", default="250", metavar="N", help="number of video frames (default 250)")
    p.add_argument("--seed", default="0", metavar="S", help="seed: scene, walk and noise (default 0)")
    p.add_argument("--size", default="640x480", metavar="WxH", help="frame size (default 640x480)")
    p.add_argument("--every", default=str(DEFAULT_EVERY), metavar="K",
                   help=f"write images/masks for frames 0, K, 2K, ... (default {DEFAULT_EVERY})")
    p.add_argument("--scene", default="corridor", metavar="corridor|room",
                   help="scene kind (default corridor)")
    p.add_argument("--building", default=None, metavar="B",
                   help="building seed: sets with the same B share wall/floor/ceiling materials "
                        "and colours (default: each set its own)")
    p.add_argument("--randomise", nargs="?", const="home", default=None,
                   metavar="PRESET",
                   help="domain randomisation (sim-to-real): home (the default preset when the "
                        "option is given alone), photometric (camera effects only: same masks), "
                        "geometry (materials, clutter, window, camera height and pitch only), "
                        "strong, or none; see docs/synth.md")
    p.add_argument("--dr", action="append", default=None, metavar="NAME=LO:HI",
                   help="override one randomisation range, e.g. --dr jpeg=50:90 --dr window=0 "
                        "(repeatable; implies --randomise)")
    p.add_argument("--fps", default="25", metavar="FPS", help="frame rate (default 25, as in the paper)")
    p.add_argument("--all-masks", action="store_true", help="also write every frame's mask to all_masks/")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from monoobs.synth import SCENE_KINDS, generate, validate
    from monoobs.synth.generate import check_target

    frames = _int("frames", args.frames, 1)
    seed = _int("seed", args.seed, 0)
    every = _int("every", args.every, 1)
    building = None if args.building is None else _int("building", args.building, 0)
    size = parse_size(args.size)
    randomisation = parse_randomisation(args.randomise, args.dr)
    try:
        fps = float(args.fps)
    except ValueError:
        raise CLIError(f"--fps must be a number, got {args.fps!r}") from None
    if args.scene not in SCENE_KINDS:
        raise CLIError(f"--scene must be one of {', '.join(SCENE_KINDS)}, got {args.scene!r}")
    try:
        validate(frames, every, size, args.scene, fps)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    out = Path(args.out)
    try:
        check_target(out)
    except FileExistsError as exc:
        raise CLIError(str(exc)) from None

    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=frames, unit="frame", desc=f"synth {out.name}", file=sys.stderr)

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.update(done - bar.n)

    try:
        m = generate(out, frames=frames, seed=seed, size=size, every=every, scene=args.scene,
                     fps=fps, all_masks=args.all_masks, building=building,
                     randomisation=randomisation, progress=progress)
    except FileExistsError as exc:
        raise CLIError(str(exc)) from None
    finally:
        if bar is not None:
            bar.close()
    print(f"{out}: {m.frames} frames {size[0]}x{size[1]} at {m.fps:g} fps ({m.scene}, seed {m.seed}), "
          f"{len(m.indices)} labelled frames in images/ + masks/"
          + ("" if randomisation is None else ", domain-randomised"))
    return 0
