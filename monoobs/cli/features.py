"""``monoobs features INPUT --every N --set all --out FILE``."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from tqdm import tqdm

from monoobs.cli import CLIError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "features",
        help="extract the per-cell features of a labelled set or a video",
        description=(
            "Extract the paper's per-cell features. INPUT is a labelled set (images/, masks/), "
            "a video file or a folder of numbered images. The PCA families are fitted on INPUT "
            "itself. Writes one row per cell with its source, frame, row, col and label."
        ),
    )
    p.add_argument("input", help="labelled set folder, video file, or image folder")
    p.add_argument("--every", type=int, default=50, help="sample every Nth frame of a video (default 50)")
    p.add_argument("--set", dest="feature_set", default="all",
                   help="feature set: all, fd, bss, brightness, or comma-separated families")
    p.add_argument("--cell-size", type=int, default=80)
    p.add_argument("--edge", choices=("drop", "pad"), default="drop")
    p.add_argument("--out", required=True, help="output table (.npz or .csv)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from monoobs.extract import FeatureExtractor, resolve_families
    from monoobs.io import count_input, item_meta, iter_input, write_feature_table

    if args.every < 1:
        raise CLIError(f"--every must be >= 1, got {args.every}")
    if Path(args.out).suffix.lower() not in (".npz", ".csv"):
        raise CLIError(f"--out {args.out}: must end in .npz or .csv")
    if not Path(args.input).exists():
        raise CLIError(f"{args.input}: no such file or folder")
    resolve_families(args.feature_set)
    ext = FeatureExtractor(args.feature_set, cell_size=args.cell_size, edge=args.edge)
    total = count_input(args.input, every=args.every)
    metas: list[dict[str, np.ndarray]] = []
    sources: list[np.ndarray] = []
    frames = []
    with tqdm(total=total, desc="features", unit="frame", disable=args.quiet) as bar:
        def inputs():
            for item in iter_input(args.input, every=args.every, cell_size=args.cell_size,
                                   edge=args.edge):
                m = item_meta(item, cell_size=args.cell_size, edge=args.edge)
                metas.append(m)
                sources.append(np.full(m["frame"].shape[0], item.source, dtype=object))
                frames.append(item.index)
                yield (item.frame, item.prev)

        raw = ext.raw_blocks(inputs(), progress=bar.update)
    X = ext.fit_raw(raw).transform_raw(raw)
    meta = {k: np.concatenate([m[k] for m in metas]) for k in metas[0]}
    source = np.concatenate(sources)
    out = write_feature_table(args.out, features=X, names=list(ext.get_feature_names_out()),
                              source=source, meta=meta)
    print(f"{out}: {X.shape[0]} cells x {X.shape[1]} features from {len(frames)} frames")
    return 0
