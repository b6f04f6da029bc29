"""Benchmark: the ten-family feature extraction at 640x480.

Prints, on real frames (sam2 bedroom resized to 640x480, TUM RGB-D pairs) and synthetic video:
* frames/s on one core (all BLAS/OpenCV threads pinned to 1) and on all cores (frame-parallel
  process pool, one single-threaded worker per core);
* ms per family;
* peak memory, and RSS along a long video (memory must be flat in video length);
* the same frames through a straightforward per-cell loop over the reference libraries the
  tests compare with (scikit-image HOG/Hessian, OpenCV moments/LK, SciPy STFT/entropy,
  scikit-learn PCA/FastICA), and the speed-up ratio.
It asserts nothing about time.  Usage: ``python bench/features.py [--frames 60] [--ref-frames 3]``.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DATA = ROOT.parent / "shared" / "data"

from monoobs.extract import FeatureExtractor, raw_cell_features, to_gray_float  # noqa: E402
from monoobs.features import FAMILIES  # noqa: E402
from monoobs.video import read_image  # noqa: E402


def _rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def real_pairs() -> list[tuple[np.ndarray, np.ndarray | None]]:
    pairs = []
    bed = sorted((DATA / "sam2-bedroom-video" / "frames").glob("*.jpg"))
    imgs = [cv2.resize(read_image(p), (640, 480), interpolation=cv2.INTER_AREA) for p in bed]
    pairs += [(imgs[i], imgs[i - 1]) for i in range(1, len(imgs))]
    tum = DATA / "tum-rgbd-pairs"
    for c in (1, 2):
        pairs.append((read_image(tum / f"case{c}_curr.png"), read_image(tum / f"case{c}_prev.png")))
    return pairs


def synthetic_pairs(n: int, tmp: Path) -> list[tuple[np.ndarray, np.ndarray | None]]:
    try:
        from monoobs import synth
    except ImportError:
        return []
    from monoobs.video import VideoReader

    synth.generate(tmp / "bench", frames=n + 1, seed=7, every=n + 1)
    r = VideoReader(tmp / "bench" / "video.mp4")
    fr = [f.image for f in r.frames()]
    return [(fr[i], fr[i - 1]) for i in range(1, len(fr))]


def fitted_extractor(pairs: list[tuple[np.ndarray, np.ndarray | None]]) -> FeatureExtractor:
    return FeatureExtractor("all").fit(pairs[: min(len(pairs), 20)])


def time_one_core(ext: FeatureExtractor, pairs: list) -> tuple[float, dict[str, float]]:
    cv2.setNumThreads(1)
    ext.transform_frame(*pairs[0])  # warm-up
    timings: dict[str, float] = {}
    t0, c0 = time.perf_counter(), time.process_time()
    for f, p in pairs:
        raw = raw_cell_features(f, p, families=ext.families_, timings=timings)
        ext.transform_raw(raw)
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    ms = {k: 1000 * v / len(pairs) for k, v in timings.items()}
    ms["_cpu_fps"] = len(pairs) / cpu
    return len(pairs) / dt, ms


_EXT: FeatureExtractor | None = None


def _init(ext: FeatureExtractor) -> None:
    global _EXT
    cv2.setNumThreads(1)
    _EXT = ext


def _one(pair: tuple[np.ndarray, np.ndarray | None]) -> int:
    assert _EXT is not None
    return _EXT.transform_frame(*pair).shape[0]


def time_all_cores(ext: FeatureExtractor, pairs: list, workers: int) -> float:
    with ProcessPoolExecutor(workers, initializer=_init, initargs=(ext,)) as pool:
        list(pool.map(_one, pairs[:workers], chunksize=1))  # warm-up
        t0 = time.perf_counter()
        list(pool.map(_one, pairs, chunksize=4))
        return len(pairs) / (time.perf_counter() - t0)


# -- the straightforward per-cell reference loop ------------------------------------------------
def reference_frame(frame: np.ndarray, prev: np.ndarray | None, cs: int = 80) -> np.ndarray:
    from scipy import ndimage, signal, stats
    from skimage.feature import hessian_matrix, hessian_matrix_eigvals, hog
    from sklearn.decomposition import PCA, FastICA

    f = to_gray_float(frame)
    p = None if prev is None else to_gray_float(prev)
    rows, cols = f.shape[0] // cs, f.shape[1] // cs
    out = []
    yy, xx = np.mgrid[-4:5, -4:5] / 4.0
    masks = [np.ones_like(xx), xx, yy, xx * xx, xx * yy, yy * yy]
    for r in range(rows):
        for c in range(cols):
            cell = f[r * cs:(r + 1) * cs, c * cs:(c + 1) * cs].astype(np.float64)
            feats = [hog(cell, orientations=9, pixels_per_cell=(20, 20), cells_per_block=(2, 2),
                         block_norm="L2-Hys", feature_vector=True)]
            gy, gx = np.gradient(cell)
            e1 = np.abs(gx) + np.abs(gy)
            feats.append(e1.reshape(16, 5, 16, 5).mean(axis=(1, 3)).ravel())
            feats.append(feats[-1] / max(feats[0].max(), 1e-12))
            H = hessian_matrix(cell, sigma=2.0, order="rc", use_gaussian_derivatives=False)
            ev = hessian_matrix_eigvals(H)
            det = H[0] * H[2] - H[1] ** 2
            feats.append(np.array([det.mean(), det.std(), *ev.mean(axis=(1, 2)), *ev.std(axis=(1, 2))]))
            m = cv2.moments(cell.astype(np.float32))
            feats.append(np.array(list(m.values()) + list(cv2.HuMoments(m).ravel())))
            feats.append(np.array([np.abs(np.tanh(0.01 * (ndimage.correlate(cell, k) - 0))).mean()
                                   for k in masks]))
            if p is not None:
                pts = np.stack(np.meshgrid(np.arange(c * cs + 4, (c + 1) * cs, 8),
                                           np.arange(r * cs + 4, (r + 1) * cs, 8)), -1)
                pts = pts.reshape(-1, 1, 2).astype(np.float32)
                nxt, st, _ = cv2.calcOpticalFlowPyrLK(p.astype(np.uint8), f.astype(np.uint8), pts, None,
                                                      winSize=(15, 15), maxLevel=3)
                fl = (nxt - pts).reshape(10, 10, 2)
                div = np.gradient(fl[..., 0], axis=1) + np.gradient(fl[..., 1], axis=0)
                feats.append(np.array([div.mean(), div.std()]))
            else:
                feats.append(np.zeros(2))
            h, _ = np.histogram(cell, bins=256, range=(0, 256))
            feats.append(np.array([stats.entropy(h + 0.0, base=2) if h.sum() else 0.0]))
            feats.append(h / max(h.sum(), 1))
            _, _, Z = signal.stft(h.astype(np.float64), nperseg=32)
            F = np.abs(Z)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    w = PCA(n_components=2, whiten=True).fit(F.T)
                    ica = FastICA(n_components=2, whiten=False, fun="logcosh", random_state=0,
                                  max_iter=200).fit(w.transform(F.T))
                    feats.append(np.concatenate([w.components_.ravel(), ica.components_.ravel()]))
                except Exception:
                    feats.append(np.zeros(4))
            out.append(np.concatenate([np.ravel(x) for x in feats]))
    return np.nan_to_num(np.array(out))


def end_to_end(ext: FeatureExtractor, pairs: list, tmp: Path) -> None:
    """Per-frame cost of features + classification + MRF smoothing, one core: the paper's
    sigmoid SVMs, the recommended boosted trees (``monoobs.boost``), the default recipe, and the
    default recipe with ``--normalise none`` (no per-frame z-scores)."""
    from threadpoolctl import threadpool_limits

    from monoobs import synth
    from monoobs.classify import BoostedCellClassifier, CellClassifier
    from monoobs.dataset import read_labelled_set
    from monoobs.training import cell_table, model_size

    synth.generate(tmp / "train", frames=400, seed=11, every=8)
    table = cell_table([read_labelled_set(tmp / "train")], FeatureExtractor("all"))
    ext2 = FeatureExtractor("all").fit_raw(table.raw)
    X = ext2.transform_raw(table.raw)
    keep = table.y != 255
    with threadpool_limits(1):  # one core: no BLAS / OpenMP threads
        # the parameters grouped CV chose for the paper's All model in docs/results.md
        # (gamma = 1/n_features, coef0 = -1, C = 1), which keep more support vectors than
        # libsvm's defaults
        cv_chosen = CellClassifier(gamma=1.0 / X.shape[1], coef0=-1.0, C=1.0)
        for name, clf in (("sigmoid SVMs, results.md's CV parameters", cv_chosen),
                          ("boosted trees", BoostedCellClassifier())):
            clf.fit(X[keep], table.y[keep])
            unit = "support vectors" if hasattr(clf, "support_vectors_") else "trees"
            _time_frames(f"{name} with {model_size(clf)} {unit}", ext2, clf, pairs)
        # the default recipe as `monoobs train` fits it (position columns in its feature step,
        # the surface split; no stills here, so no mirrored copies), smoothing included below
        from monoobs.training import DEFAULT_RECIPE, train_spec

        model = train_spec(table, DEFAULT_RECIPE)
        clf = model.named_steps["classifier"]
        _time_frames(f"default recipe ({DEFAULT_RECIPE['name']}) with {model_size(clf)} trees"
                     f"{' + surface split' if clf.surfaces_ is not None else ''}",
                     model.named_steps["features"], clf, pairs)
        # the same without its per-frame z-scores (`monoobs train --normalise none`)
        from monoobs.training import normalised_recipe

        model = train_spec(table, normalised_recipe(DEFAULT_RECIPE, None))
        clf = model.named_steps["classifier"]
        _time_frames(f"default recipe with --normalise none, {model_size(clf)} trees",
                     model.named_steps["features"], clf, pairs)


def _time_frames(what: str, ext: FeatureExtractor, clf, pairs: list) -> None:
    from monoobs.smooth import smooth_scores

    t_feat = t_clf = t_smooth = 0.0
    scores = []
    for f, p in pairs:
        t0 = time.perf_counter()
        Xf = ext.transform_frame(f, p)
        t1 = time.perf_counter()
        d = clf.decision_function(Xf)
        clf.labels_from_decision(d)  # the labels from the same decision values (as the pipeline)
        if hasattr(clf, "surface_labels"):
            clf.surface_labels(Xf)  # the surface split, where the model has one
        t2 = time.perf_counter()
        scores.append(d.reshape(6, 8, -1))
        smooth_scores(np.stack(scores[-2:]), classes=list(clf.classes_))
        t3 = time.perf_counter()
        t_feat += t1 - t0
        t_clf += t2 - t1
        t_smooth += t3 - t2
    n = len(pairs)
    total = (t_feat + t_clf + t_smooth) / n
    print(f"  end to end (one core, {what}): features "
          f"{1000 * t_feat / n:.1f} + classify {1000 * t_clf / n:.1f} + smooth "
          f"{1000 * t_smooth / n:.1f} = {1000 * total:.1f} ms/frame ({1 / total:.1f} frames/s)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60, help="frames per timing run")
    ap.add_argument("--ref-frames", type=int, default=3, help="frames through the per-cell loop")
    ap.add_argument("--long", type=int, default=400, help="frames of the memory-flatness run")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    workers = os.cpu_count() or 1
    print(f"monoobs feature benchmark: 640x480, 48 cells/frame, {workers} cores, OpenCV {cv2.__version__}")
    print("load average at the start: " + " / ".join(f"{v:.2f}" for v in os.getloadavg()))
    with tempfile.TemporaryDirectory() as tmp:
        sets = {"real (bedroom 640x480 + TUM)": real_pairs(),
                "synthetic": synthetic_pairs(args.frames, Path(tmp))}
        ext = fitted_extractor(sets["real (bedroom 640x480 + TUM)"])
        print(f"features per cell: {ext.n_features_out_} ({', '.join(FAMILIES)})")
        for name, pairs in sets.items():
            if not pairs:
                print(f"[{name}] skipped: generator not available")
                continue
            pairs = (pairs * (1 + args.frames // len(pairs)))[: args.frames]
            fps1, ms = time_one_core(ext, pairs)
            cpu_fps = ms.pop("_cpu_fps")
            fpsn = time_all_cores(ext, pairs, workers)
            print(f"[{name}] {len(pairs)} frames")
            print(f"  one core : {fps1:7.1f} frames/s wall ({1000 / fps1:.1f} ms/frame), "
                  f"{cpu_fps:.1f} frames/s of CPU time ({1000 / cpu_fps:.1f} ms CPU/frame)")
            print(f"  {workers} cores  : {fpsn:7.1f} frames/s (frame-parallel process pool)")
            print("  ms/frame per family: " + ", ".join(f"{k} {v:.2f}" for k, v in ms.items()))
            if name.startswith("real"):
                n = min(args.ref_frames, len(pairs))
                t0 = time.perf_counter()
                for f, p in pairs[:n]:
                    reference_frame(f, p)
                ref_fps = n / (time.perf_counter() - t0)
                print(f"  per-cell reference loop: {ref_fps:.2f} frames/s on one core "
                      f"-> speed-up x{fps1 / ref_fps:.0f}")
        # end to end on one core: features + classification + smoothing per frame
        syn = sets["synthetic"]
        if syn:
            end_to_end(ext, syn, Path(tmp))
        # memory flat in video length: RSS along a long synthetic video through the pipeline
        try:
            from monoobs import synth
            from monoobs.pipeline import iter_video

            synth.generate(Path(tmp) / "long", frames=args.long, seed=3, every=args.long)
            marks = []
            for i, _ in enumerate(iter_video(Path(tmp) / "long" / "video.mp4", ext, every=1)):
                if (i + 1) in (50, args.long // 2, args.long):
                    marks.append((i + 1, _rss_mb()))
            print("  RSS along a long video: " + ", ".join(f"{n} frames {m:.0f} MB" for n, m in marks))
        except ImportError:
            pass
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak memory (this process): {peak:.0f} MB")
    print("load average at the end: " + " / ".join(f"{v:.2f}" for v in os.getloadavg()))


if __name__ == "__main__":
    main()
