"""Scratch timing of the gradient, Hessian and moment families on one core (not a benchmark).

Run: OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/_scratch_gradient.py
"""

import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from monoobs.grid import crop_to_grid  # noqa: E402
from monoobs.video import read_image  # noqa: E402

cv2.setNumThreads(1)
IMG = "../shared/data/nyuv2-sample/images/nyuv2-sample.png"


def timeit(fn, n=50, blocks=8):
    """(best block median wall ms, median and 5th percentile thread-CPU ms).

    The machine is shared: the best block is the one least disturbed by other processes, and
    the thread's CPU time ignores the time it waited for a core.
    """
    for _ in range(10):
        fn()
    meds, cpu = [], []
    for _ in range(blocks):
        ts = []
        for _ in range(n):
            t0, c0 = time.perf_counter(), time.thread_time()
            fn()
            ts.append(time.perf_counter() - t0)
            cpu.append(time.thread_time() - c0)
        meds.append(np.median(ts))
    return min(meds) * 1e3, np.median(cpu) * 1e3, np.percentile(cpu, 5) * 1e3


def main():
    frame = np.ascontiguousarray(crop_to_grid(read_image(IMG))).astype(np.float32)
    from monoobs.features import gradient

    fams = {
        "hog": lambda: gradient.hog_features(frame),
        "e1": lambda: gradient.e1_descriptors(frame),
        "ehog": lambda: gradient.ehog_descriptors(frame),
        "e1+ehog": lambda: gradient.energy_descriptors(frame),
    }
    try:
        from monoobs.features import hessian

        fams["hessian"] = lambda: hessian.hessian_features(frame)
    except ImportError:
        pass
    try:
        from monoobs.features import moments

        fams["moments"] = lambda: moments.moment_features(frame)
    except ImportError:
        pass
    for name, fn in fams.items():
        best, cpu, cpu5 = timeit(fn)
        print(f"{name:8s} wall (best block median) {best:6.2f} ms   "
              f"thread CPU median {cpu:6.2f} ms, 5th percentile {cpu5:6.2f} ms")


if __name__ == "__main__":
    main()
