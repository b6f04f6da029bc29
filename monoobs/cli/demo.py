"""``monoobs demo``: generate a small synthetic set, extract its features, print a summary."""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from monoobs.cli import CLIError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help="generate a synthetic labelled video, extract its features, print a summary",
        description="Generate a small synthetic labelled video with monoobs.synth, extract the "
                    "ten features of its sampled frames and print what came out.",
    )
    p.add_argument("--out", default=None, help="where to write the synthetic set (default: a temp dir)")
    p.add_argument("--frames", type=int, default=100)
    p.add_argument("--every", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from monoobs import synth
    from monoobs.dataset import read_labelled_set
    from monoobs.extract import FeatureExtractor
    from monoobs.io import read_set_items
    from monoobs.labels import LABEL_NAMES, UNLABELLED

    if args.frames < 2 or args.every < 1:
        raise CLIError("--frames must be >= 2 and --every >= 1")
    tmp = None
    if args.out is None:
        tmp = tempfile.TemporaryDirectory(prefix="monoobs-demo-")
        out = Path(tmp.name) / "demo"
    else:
        out = Path(args.out)
    try:
        with tqdm(total=args.frames, desc="synth", unit="frame", disable=args.quiet) as bar:
            synth.generate(out, frames=args.frames, seed=args.seed, every=args.every,
                           progress=lambda done, total: bar.update(done - bar.n))
        ls = read_labelled_set(out)
        items = list(read_set_items(ls))
        ext = FeatureExtractor("all")
        t0 = time.perf_counter()
        with tqdm(total=len(items), desc="features", unit="frame", disable=args.quiet) as bar:
            raw = ext.raw_blocks(((it.frame, it.prev) for it in items), progress=bar.update)
        X = ext.fit_raw(raw).transform_raw(raw)
        dt = time.perf_counter() - t0
        y = np.concatenate([it.labels.reshape(-1) for it in items if it.labels is not None])
        print(f"synthetic set: {out} ({args.frames} frames, {len(items)} sampled every {args.every})")
        print(f"features: {X.shape[0]} cells x {X.shape[1]} columns, "
              f"{len(items) / dt:.1f} frames/s, all finite: {bool(np.isfinite(X).all())}")
        for fam, sl in ext.family_slices().items():
            print(f"  {fam:<9} {sl.stop - sl.start:4d} columns")
        counts = {LABEL_NAMES.get(int(k), "unlabelled" if k == UNLABELLED else str(k)): int(v)
                  for k, v in zip(*np.unique(y, return_counts=True), strict=True)}
        print("cell labels: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    finally:
        if tmp is not None:
            tmp.cleanup()
    return 0
