"""Benchmark: the full agreement report for 5 annotators x 1,000 frames x 48 cells.

Run ``.venv/bin/python bench/agreement.py [--annotators 5] [--frames 1000] [--cells 48]
[--boot 200] [--repeat 5]``.  Builds 240,000 simulated ratings (every annotator rates every
cell, 80% correct), then times building the :class:`~monoobs.agreement.Ratings` table and
:func:`~monoobs.agreement.agreement_report` (+ ``to_dict``) without and with the bootstrap;
prints the best and median wall time of ``--repeat`` runs, the best CPU time and the load
average (the machine is shared).
No assertions.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from monoobs.agreement import Ratings, agreement_report  # noqa: E402

NAMES = np.array(["wall", "floor", "ceiling", "object"])


def ratings_columns(n_raters: int, n_frames: int, n_cells: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    truth = rng.choice(4, size=(n_frames, n_cells), p=[0.45, 0.2, 0.1, 0.25])
    frame, cell = np.meshgrid(np.arange(n_frames), np.arange(n_cells), indexing="ij")
    cols: dict[str, list[np.ndarray]] = {k: [] for k in ("f", "r", "c", "a", "l")}
    for j in range(n_raters):
        wrong = rng.random(truth.shape) < 0.2
        lab = np.where(wrong, rng.integers(0, 4, truth.shape), truth)
        cols["f"].append(frame.ravel())
        cols["r"].append(cell.ravel() // 8)
        cols["c"].append(cell.ravel() % 8)
        cols["a"].append(np.full(truth.size, f"annotator{j}"))
        cols["l"].append(NAMES[lab.ravel()])
    c = {k: np.concatenate(v) for k, v in cols.items()}
    video = np.full(c["f"].size, "video-1")
    return video, c["f"], c["r"], c["c"], c["a"], c["l"]


def _time(fn, repeat: int) -> tuple[float, float, float]:
    """Best and median wall time, and the best CPU time of this process (less sensitive to
    other processes on a shared machine)."""
    times, cpu = [], []
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        fn()
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return min(times), statistics.median(times), min(cpu)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--annotators", type=int, default=5)
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--cells", type=int, default=48)
    ap.add_argument("--boot", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)
    cols = ratings_columns(args.annotators, args.frames, args.cells)
    n = cols[0].size
    print(f"{args.annotators} annotators x {args.frames} frames x {args.cells} cells = "
          f"{n} ratings; load average before {os.getloadavg()[0]:.2f}")
    ratings = Ratings.from_arrays(*cols)
    for label, fn in (
        ("Ratings.from_arrays", lambda: Ratings.from_arrays(*cols)),
        ("report, no bootstrap", lambda: agreement_report(ratings, n_boot=0).to_dict()),
        (f"report, {args.boot} bootstrap", lambda: agreement_report(ratings,
                                                                     n_boot=args.boot).to_dict()),
        ("report, 2 classes, no bootstrap",
         lambda: agreement_report(ratings, classes=2, n_boot=0).to_dict()),
    ):
        best, med, cpu = _time(fn, args.repeat)
        print(f"{label:<34} best {best * 1000:7.1f} ms   median {med * 1000:7.1f} ms   "
              f"cpu {cpu * 1000:7.1f} ms")
    la = os.getloadavg()
    print(f"load average after: {la[0]:.2f} {la[1]:.2f} {la[2]:.2f} ({os.cpu_count()} CPUs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
