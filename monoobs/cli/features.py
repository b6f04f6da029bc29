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
            "itself (its first --fit-frames sampled frames). Writes one row per cell with its "
            "source, frame, row, col and label, as the frames come; the file appears only when "
            "complete."
        ),
    )
    p.add_argument("input", help="labelled set folder, video file, or image folder")
    p.add_argument("--every", type=int, default=50, help="sample every Nth frame of a video (default 50)")
    p.add_argument("--set", dest="feature_set", default="all",
                   help="feature set: all, fd, bss, brightness, or comma-separated families")
    p.add_argument("--cell-size", type=int, default=80)
    p.add_argument("--edge", choices=("drop", "pad"), default="drop")
    p.add_argument("--out", required=True, help="output table (.npz or .csv)")
    p.add_argument("--fit-frames", type=int, default=100, metavar="N",
                   help="fit the PCA bases on the first N sampled frames (default 100; all "
                        "of them when INPUT has fewer): memory is bounded by N frames of raw "
                        "blocks (~1.1 MB each at 640x480), rows are written as they come")
    p.add_argument("--workers", type=int, default=1,
                   help="frame-parallel processes, for the fit frames too (default 1: this "
                        "process)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import itertools
    from collections import deque

    from monoobs.cli.models import cli_start_method
    from monoobs.extract import FeatureExtractor, resolve_families
    from monoobs.io import FeatureTableWriter, count_input, item_meta, iter_input
    from monoobs.predict import iter_features, iter_raw_blocks, process_pool

    if args.every < 1:
        raise CLIError(f"--every must be >= 1, got {args.every}")
    if args.fit_frames < 1:
        raise CLIError(f"--fit-frames must be >= 1, got {args.fit_frames}")
    if args.workers < 1:
        raise CLIError(f"--workers must be >= 1, got {args.workers}")
    if Path(args.out).suffix.lower() not in (".npz", ".csv"):
        raise CLIError(f"--out {args.out}: must end in .npz or .csv")
    if not Path(args.input).exists():
        raise CLIError(f"{args.input}: no such file or folder")
    families = resolve_families(args.feature_set)
    ext = FeatureExtractor(args.feature_set, cell_size=args.cell_size, edge=args.edge)
    total = count_input(args.input, every=args.every)
    items = iter_input(args.input, every=args.every, cell_size=args.cell_size, edge=args.edge)
    n_frames = 0
    # the pool first: a fork-based pool must fork before the decoder thread exists
    pool = (process_pool(args.workers, start_method=cli_start_method())
            if args.workers > 1 else None)
    try:
        with tqdm(total=total, desc="features", unit="frame", disable=args.quiet) as bar:
            # 1. the first --fit-frames frames: raw blocks kept (computed on the workers too),
            #    the PCA bases fitted on them
            parts: dict[str, list[np.ndarray]] = {f: [] for f in families}
            head: list[tuple[str, dict[str, np.ndarray]]] = []

            def head_frames():  # the frames are not kept, only their raw blocks
                for item in itertools.islice(items, args.fit_frames):
                    head.append((item.source, item_meta(item, cell_size=args.cell_size,
                                                        edge=args.edge)))
                    yield item.index, item.frame, item.prev

            for _, raw in iter_raw_blocks(head_frames(), families, cell_size=args.cell_size,
                                          edge=args.edge, executor=pool, what=str(args.input)):
                for f in families:
                    parts[f].append(raw[f])
                bar.update(1)
            if not head:
                raise CLIError(f"{args.input}: no frames to featurise")
            # family by family, each list freed as it is joined: the peak is the blocks plus
            # one family's list, not twice the blocks
            blocks = {f: np.concatenate(parts.pop(f), axis=0) for f in families}
            X0 = ext.fit_raw(blocks).transform_raw(blocks)
            del blocks
            with FeatureTableWriter(args.out, list(ext.get_feature_names_out())) as writer:
                start = 0
                for source, meta in head:
                    n = len(meta["frame"])
                    writer.append(X0[start:start + n], source, meta)
                    start += n
                n_frames = len(head)
                del X0
                head.clear()
                # 2. the rest, streamed: each frame's rows are written as they come
                pending: deque[tuple[str, dict[str, np.ndarray]]] = deque()

                def frames():
                    for item in items:
                        pending.append((item.source, item_meta(item, cell_size=args.cell_size,
                                                               edge=args.edge)))
                        yield item.index, item.frame, item.prev

                for _, X in iter_features(frames(), ext, executor=pool, what=str(args.input)):
                    source, meta = pending.popleft()
                    writer.append(X, source, meta)
                    n_frames += 1
                    bar.update(1)
                out = writer.commit()
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    print(f"{out}: {writer.n_rows} cells x {ext.n_features_out_} features from {n_frames} frames")
    return 0
