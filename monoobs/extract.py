"""``FeatureExtractor``: frames in, one row of the paper's features per 80x80 cell out.

A scikit-learn transformer.  ``fit`` learns the PCA bases of the three PCA families
(e1 energy, energy of HOG, histogram); every other family needs no fitting.  Inputs are
sequences of frames, each either an image (grayscale or RGB; no previous frame, so flow takes
its "no previous frame" value) or a ``(frame, previous_frame)`` pair.  Output rows are cells
in frame order, then row-major within a frame (:func:`monoobs.grid.cell_view`).

Because one input sample (a frame) becomes many output rows (its cells), the extractor cannot
follow the "same number of samples in and out" part of the transformer contract; the rest of
it holds (``tests/lib/test_extract.py`` checks the explained subset).  In a ``Pipeline`` it is
the first step, before :class:`monoobs.classify.CellClassifier`, with ``y`` given per cell.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from contextlib import nullcontext
from functools import lru_cache
from typing import Any

import cv2
import numpy as np
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.decomposition import PCA
from sklearn.utils.validation import check_is_fitted

from monoobs.features import FAMILIES
from monoobs.features._checks import known_finite
from monoobs.grid import EdgePolicy, crop_to_grid

#: named feature sets: the paper's three models, and a brightness-only baseline
FEATURE_SETS: dict[str, tuple[str, ...]] = {
    "all": FAMILIES,
    "fd": ("flow",),
    "bss": ("bss",),
    "brightness": ("brightness",),
}
#: families whose raw descriptor is projected on a PCA basis learned in ``fit``
PCA_FAMILIES = ("e1", "ehog", "hist_pca")
KNOWN_FAMILIES = FAMILIES + ("brightness",)

FrameInput = np.ndarray | tuple[np.ndarray, np.ndarray | None]


def resolve_families(features: str | Sequence[str]) -> tuple[str, ...]:
    """Family names for a feature-set spec: ``"all"``, ``"fd"``, ``"bss"``, ``"brightness"``,
    a comma-separated string or a list of family names (order kept, duplicates dropped).

    Raises
    ------
    ValueError
        For an unknown set or family name, listing the valid ones.
    """
    if isinstance(features, str):
        if features in FEATURE_SETS:
            return FEATURE_SETS[features]
        names = [f.strip() for f in features.split(",") if f.strip()]
    else:
        names = list(features)
    out: list[str] = []
    for n in names:
        if n in FEATURE_SETS and len(names) > 1:
            out.extend(FEATURE_SETS[n])
        elif n in FEATURE_SETS:
            return FEATURE_SETS[n]
        elif n in KNOWN_FAMILIES:
            out.append(n)
        else:
            raise ValueError(
                f"unknown feature family {n!r}; expected a set ({', '.join(FEATURE_SETS)}) "
                f"or families ({', '.join(KNOWN_FAMILIES)})"
            )
    if not out:
        raise ValueError("no feature family selected")
    return tuple(dict.fromkeys(out))


def to_gray_float(frame: np.ndarray, *, cell_size: int = 80, edge: EdgePolicy = "drop") -> np.ndarray:
    """A frame as contiguous float32 grayscale (0..255) covering the grid (paper: RGB -> gray)."""
    f = np.asarray(frame)
    if f.ndim == 3:
        if f.shape[2] == 4:
            f = f[:, :, :3]
        f = cv2.cvtColor(np.ascontiguousarray(f, dtype=np.uint8) if f.dtype != np.float32 else f,
                         cv2.COLOR_RGB2GRAY)
    elif f.ndim != 2:
        raise ValueError(f"a frame must be (H, W) or (H, W, 3), got shape {f.shape}")
    f = crop_to_grid(f, cell_size=cell_size, edge=edge)
    return np.ascontiguousarray(f, dtype=np.float32)


def _gray_and_levels(frame: np.ndarray, *, cell_size: int, edge: EdgePolicy,
                     levels: bool, gray: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """``(to_gray_float(frame), its 8-bit grey levels or None)``.

    The levels are what the flow and histogram families quantise the float frame to
    (round half to even, saturate at 0 and 255).  For an 8-bit frame (a decoded video) they
    are its own grey values, exactly: no conversion back from float32 is needed.  With
    ``levels=False`` (no family wants them) the second item is ``None``; with ``gray=False``
    (only the levels are used: a previous frame) an 8-bit frame's first item is its levels.
    """
    f = np.asarray(frame)
    if f.dtype == np.uint8 and (f.ndim == 2 or (f.ndim == 3 and f.shape[2] in (3, 4))):
        g = f if f.ndim == 2 else cv2.cvtColor(np.ascontiguousarray(f[:, :, :3]),
                                               cv2.COLOR_RGB2GRAY)
        q = np.ascontiguousarray(crop_to_grid(g, cell_size=cell_size, edge=edge))
        return (q.astype(np.float32) if gray else q), (q if levels else None)
    g32 = to_gray_float(frame, cell_size=cell_size, edge=edge)
    if not levels:
        return g32, None
    from monoobs.features.histogram import _levels

    return g32, np.ascontiguousarray(_levels(g32))


#: families that only see a frame's 8-bit grey levels (they quantise it first)
_LEVEL_FAMILIES = frozenset({"flow", "entropy", "hist_pca", "bss"})


def _brightness(frame: np.ndarray, *, cell_size: int) -> np.ndarray:
    from monoobs.grid import cell_view

    v = cell_view(frame, cell_size=cell_size)
    flat = v.reshape(v.shape[0] * v.shape[1], -1).astype(np.float64)
    return np.stack([flat.mean(axis=1), flat.std(axis=1)], axis=1)


@lru_cache(maxsize=1)
def _family_functions() -> dict[str, Callable[..., np.ndarray]]:
    """Family name -> ``f(frame, prev, cell_size) -> (n_cells, k)`` raw block."""
    from monoobs.features import flow, gradient, hessian, histogram, moments, texture

    return {
        "hog": lambda f, p, s: gradient.hog_features(f, cell_size=s),
        "e1": lambda f, p, s: gradient.e1_descriptors(f, cell_size=s),
        "ehog": lambda f, p, s: gradient.ehog_descriptors(f, cell_size=s),
        "hessian": lambda f, p, s: hessian.hessian_features(f, cell_size=s),
        "moments": lambda f, p, s: moments.moment_features(f, cell_size=s),
        "texture": lambda f, p, s: texture.texture_features(f, cell_size=s),
        "flow": lambda f, p, s: flow.flow_divergence_features(f, p, cell_size=s),
        "entropy": lambda f, p, s: histogram.entropy_features(f, cell_size=s),
        "hist_pca": lambda f, p, s: histogram.histogram_descriptors(f, cell_size=s),
        "bss": lambda f, p, s: histogram.bss_features(f, cell_size=s),
        "brightness": lambda f, p, s: _brightness(f, cell_size=s),
    }


def _family_names(cell_size: int) -> dict[str, Callable[[], list[str]]]:
    """Family name -> column names, for the non-PCA families."""
    from monoobs.features import flow, gradient, hessian, histogram, moments, texture

    return {
        "hog": lambda: gradient.hog_names(cell_size=cell_size),
        "hessian": lambda: hessian.hessian_names(cell_size=cell_size),
        "moments": lambda: moments.moment_names(cell_size=cell_size),
        "texture": lambda: texture.texture_names(),
        "flow": lambda: flow.flow_divergence_names(),
        "entropy": lambda: histogram.entropy_names(),
        "bss": lambda: histogram.bss_names(),
        "brightness": lambda: ["brightness_mean", "brightness_std"],
    }


def raw_cell_features(frame: np.ndarray, prev: np.ndarray | None = None, *,
                      families: Sequence[str] = FAMILIES, cell_size: int = 80,
                      edge: EdgePolicy = "drop",
                      timings: dict[str, float] | None = None) -> dict[str, np.ndarray]:
    """Every selected family's raw per-cell block for one frame (PCA families before projection).

    Parameters
    ----------
    frame, prev : ndarray
        The frame and the one before it in its video (``None``: no previous frame).
    families : sequence of str
    cell_size, edge
        The grid (``monoobs.grid``).
    timings : dict, optional
        If given, CPU seconds of this thread spent per family are added to it (for
        benchmarks: CPU time, not wall time, so a busy machine does not inflate them).

    Returns
    -------
    dict of family -> ndarray (n_cells, k)
    """
    want_levels = not _LEVEL_FAMILIES.isdisjoint(families)
    f, q = _gray_and_levels(frame, cell_size=cell_size, edge=edge, levels=want_levels)
    p = qp = None
    if prev is not None:
        # only flow looks at the previous frame, and only at its levels
        p, qp = _gray_and_levels(prev, cell_size=cell_size, edge=edge,
                                 levels="flow" in families, gray=False)
        if p.shape != f.shape:
            raise ValueError(f"previous frame is {p.shape[::-1]} but the frame is {f.shape[::-1]}")
    # a frame made from 8-bit levels holds no NaN: the families need not scan it again
    with (known_finite(f) if np.asarray(frame).dtype == np.uint8 else nullcontext()):
        return _family_blocks(f, q, p, qp, families, cell_size, timings)


def _family_blocks(f: np.ndarray, q: np.ndarray | None, p: np.ndarray | None,
                   qp: np.ndarray | None, families: Sequence[str], cell_size: int,
                   timings: dict[str, float] | None) -> dict[str, np.ndarray]:
    """The blocks of :func:`raw_cell_features` from its grey frame ``f``, levels ``q`` and the
    previous frame's ``p`` / ``qp``."""
    import time

    fns = _family_functions()
    out: dict[str, np.ndarray] = {}
    # work shared between families: one gradient for e1 + eHOG, one histogram pass for
    # entropy, histogram PCA and BSS (the same values as the separate calls, bit for bit);
    # the flow and histogram families get the 8-bit levels they would quantise the frame to
    shared = _shared_blocks(f, q, families, cell_size, timings)
    for fam in families:
        if fam in shared:
            out[fam] = shared[fam]
            continue
        t0 = time.thread_time()
        if fam in _LEVEL_FAMILIES:
            block = np.asarray(fns[fam](q, qp if p is not None else None, cell_size),
                               dtype=np.float64)
        else:
            block = np.asarray(fns[fam](f, p, cell_size), dtype=np.float64)
        if timings is not None:
            timings[fam] = timings.get(fam, 0.0) + time.thread_time() - t0
        out[fam] = block
    return out


def _shared_blocks(f: np.ndarray, q: np.ndarray | None, families: Sequence[str], cell_size: int,
                   timings: dict[str, float] | None) -> dict[str, np.ndarray]:
    import time

    from monoobs.features import gradient, histogram

    out: dict[str, np.ndarray] = {}
    if "e1" in families and "ehog" in families and "hog" in families:
        # one frame gradient and one orientation binning for the three gradient families
        t0 = time.thread_time()
        hog, e1, ehog = gradient.gradient_descriptors(f, cell_size=cell_size)
        out["hog"] = hog
        out["e1"], out["ehog"] = np.asarray(e1, np.float64), np.asarray(ehog, np.float64)
        if timings is not None:
            third = (time.thread_time() - t0) / 3
            for fam in ("hog", "e1", "ehog"):
                timings[fam] = timings.get(fam, 0.0) + third
    elif "e1" in families and "ehog" in families:
        t0 = time.thread_time()
        e1, ehog = gradient.energy_descriptors(f, cell_size=cell_size)
        out["e1"], out["ehog"] = np.asarray(e1, np.float64), np.asarray(ehog, np.float64)
        if timings is not None:
            half = (time.thread_time() - t0) / 2
            timings["e1"] = timings.get("e1", 0.0) + half
            timings["ehog"] = timings.get("ehog", 0.0) + half
    hist_fams = [x for x in ("entropy", "hist_pca", "bss") if x in families]
    if len(hist_fams) > 1:
        t0 = time.thread_time()
        counts = histogram.cell_histograms(q if q is not None else f, cell_size=cell_size)
        t_hist = time.thread_time() - t0
        for fam in hist_fams:
            t1 = time.thread_time()
            if fam == "entropy":
                out[fam] = np.asarray(histogram.entropy_from_histograms(counts), np.float64).reshape(len(counts), -1)
            elif fam == "hist_pca":
                out[fam] = counts / float(cell_size * cell_size)
            else:
                out[fam] = np.asarray(histogram.bss_from_histograms(counts), np.float64)
            if timings is not None:
                timings[fam] = timings.get(fam, 0.0) + time.thread_time() - t1 + t_hist / len(hist_fams)
    return out


def iter_inputs(X: Iterable[FrameInput]) -> Iterable[tuple[np.ndarray, np.ndarray | None]]:
    if isinstance(X, np.ndarray) and X.ndim in (2, 3) and X.dtype != object:
        # a single frame given bare would be ambiguous with a stack of 2-D frames
        if X.ndim == 2:
            raise ValueError("X must be a sequence of frames, got a single 2-D array")
    for item in X:
        if isinstance(item, tuple):
            if len(item) != 2:
                raise ValueError("a frame pair must be (frame, previous_frame)")
            yield item[0], item[1]
        else:
            yield item, None


class FeatureExtractor(TransformerMixin, BaseEstimator):
    """Per-cell features of the paper (section III.B) as a scikit-learn transformer.

    Parameters
    ----------
    features : str or list of str, default "all"
        ``"all"`` (the ten families), ``"fd"`` (flow divergence only), ``"bss"`` (blind source
        separation only), ``"brightness"`` (cell mean and std: a baseline), or family names.
    cell_size : int, default 80
    edge : {"drop", "pad"}, default "drop"
        Partial right/bottom strip policy (``monoobs.grid``).
    n_components : int, default 8
        Principal components kept for each PCA family (e1, eHOG, histogram).
    random_state : int, default 0
        Seed of the PCA solver (for determinism).

    Attributes
    ----------
    families_ : tuple of str
    pca_ : dict of family -> fitted ``sklearn.decomposition.PCA``
    feature_names_out_ : ndarray of str
    n_features_out_ : int
    """

    def __init__(self, features: str | Sequence[str] = "all", *, cell_size: int = 80,
                 edge: EdgePolicy = "drop", n_components: int = 8, random_state: int = 0) -> None:
        self.features = features
        self.cell_size = cell_size
        self.edge = edge
        self.n_components = n_components
        self.random_state = random_state

    # -- raw blocks ---------------------------------------------------------------------------
    def _validate_params(self) -> tuple[str, ...]:
        if not isinstance(self.cell_size, int | np.integer) or self.cell_size < 8:
            raise ValueError(f"cell_size must be an int >= 8, got {self.cell_size!r}")
        if self.edge not in ("drop", "pad"):
            raise ValueError(f"edge must be 'drop' or 'pad', got {self.edge!r}")
        if not isinstance(self.n_components, int | np.integer) or self.n_components < 1:
            raise ValueError(f"n_components must be an int >= 1, got {self.n_components!r}")
        return resolve_families(self.features)

    def raw_blocks(self, X: Iterable[FrameInput], *,
                   progress: Callable[[int], None] | None = None) -> dict[str, np.ndarray]:
        """Raw per-family blocks for all frames of ``X``, rows stacked in frame order."""
        families = self._validate_params()
        parts: dict[str, list[np.ndarray]] = {f: [] for f in families}
        n = 0
        for frame, prev in iter_inputs(X):
            raw = raw_cell_features(frame, prev, families=families, cell_size=self.cell_size,
                                    edge=self.edge)
            for f in families:
                parts[f].append(raw[f])
            n += 1
            if progress is not None:
                progress(1)
        if n == 0:
            raise ValueError("X holds no frames")
        return {f: np.concatenate(v, axis=0) for f, v in parts.items()}

    # -- fitting ------------------------------------------------------------------------------
    def fit_raw(self, raw: dict[str, np.ndarray]) -> FeatureExtractor:
        """Fit the PCA bases on precomputed raw blocks (see :meth:`raw_blocks`)."""
        families = self._validate_params()
        self.families_ = families
        self.pca_ = {}
        widths: dict[str, int] = {}
        for fam in families:
            block = raw[fam]
            if fam in PCA_FAMILIES:
                k = int(min(self.n_components, block.shape[0], block.shape[1]))
                pca = PCA(n_components=k, svd_solver="full", random_state=self.random_state)
                with np.errstate(invalid="ignore", divide="ignore"):
                    pca.fit(block)  # a constant block (flat frames) has no variance ratio
                _fix_pca_signs(pca)
                self.pca_[fam] = pca
                widths[fam] = k
            else:
                widths[fam] = block.shape[1]
        names: list[str] = []
        name_fns = _family_names(int(self.cell_size))
        for fam in families:
            if fam in PCA_FAMILIES:
                names += [f"{fam}_{i:02d}" if fam == "hist_pca" else f"{fam}_pca_{i:02d}"
                          for i in range(widths[fam])]
            else:
                fam_names = name_fns[fam]()
                if len(fam_names) != widths[fam]:
                    raise RuntimeError(f"{fam}: {len(fam_names)} names for {widths[fam]} columns")
                names += fam_names
        self.feature_names_out_ = np.asarray(names, dtype=object)
        self.n_features_out_ = len(names)
        self.widths_ = widths
        return self

    def transform_raw(self, raw: dict[str, np.ndarray]) -> np.ndarray:
        """Feature rows from precomputed raw blocks (PCA families projected)."""
        check_is_fitted(self, "pca_")
        cols = []
        for fam in self.families_:
            block = raw[fam]
            if fam in self.pca_:
                block = _project(self.pca_[fam], block, fam)
            cols.append(np.asarray(block, dtype=np.float64))
        out = np.concatenate(cols, axis=1)
        return np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0)

    def fit(self, X: Iterable[FrameInput], y: Any = None) -> FeatureExtractor:
        """Learn the PCA bases from the frames of ``X`` (``y`` is ignored)."""
        return self.fit_raw(self.raw_blocks(X))

    def fit_transform(self, X: Iterable[FrameInput], y: Any = None, **fit_params: Any) -> np.ndarray:
        raw = self.raw_blocks(X)
        return self.fit_raw(raw).transform_raw(raw)

    def transform(self, X: Iterable[FrameInput]) -> np.ndarray:
        """Feature rows ``(n_cells_total, n_features_out_)`` for the frames of ``X``."""
        check_is_fitted(self, "pca_")
        return self.transform_raw(self.raw_blocks(X))

    def transform_frame(self, frame: np.ndarray, prev: np.ndarray | None = None) -> np.ndarray:
        """Feature rows ``(n_cells, n_features_out_)`` of one frame: the per-frame hot path."""
        check_is_fitted(self, "pca_")
        raw = raw_cell_features(frame, prev, families=self.families_, cell_size=self.cell_size,
                                edge=self.edge)
        return self.transform_raw(raw)

    def get_feature_names_out(self, input_features: Any = None) -> np.ndarray:
        check_is_fitted(self, "feature_names_out_")
        return self.feature_names_out_.copy()

    def family_slices(self) -> dict[str, slice]:
        """Column range of each family in the output."""
        check_is_fitted(self, "widths_")
        out, start = {}, 0
        for fam in self.families_:
            w = int(self.widths_[fam])
            out[fam] = slice(start, start + w)
            start += w
        return out

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.two_d_array = False
        tags.requires_fit = True
        tags.non_deterministic = False
        return tags


def _project(pca: PCA, block: np.ndarray, fam: str) -> np.ndarray:
    """``pca.transform(block)`` without scikit-learn's per-call validation (a third of a
    millisecond per frame on the hot path): the same arithmetic as its ``_transform``,
    ``X @ components.T - mean @ components.T``, hence the same values bit for bit
    (``tests/lib/test_extract.py``).  Whitened bases go through ``transform`` itself.

    Raises
    ------
    ValueError
        For a block that is not 2-D with the basis's width, or holds NaN or infinity (as
        scikit-learn would).
    """
    x = np.asarray(block, dtype=np.float64)
    comps = pca.components_
    if pca.whiten or x.ndim != 2 or x.shape[1] != comps.shape[1]:
        return np.asarray(pca.transform(x))
    if not np.isfinite(x).all():
        raise ValueError(f"{fam}: the raw block holds NaN or infinite values")
    out = x @ comps.T
    out -= pca.mean_.reshape(1, -1) @ comps.T
    return out


def _fix_pca_signs(pca: PCA) -> None:
    """Make each component's largest-|.| loading positive (PCA's sign is arbitrary)."""
    comps = pca.components_
    idx = np.argmax(np.abs(comps), axis=1)
    signs = np.sign(comps[np.arange(comps.shape[0]), idx])
    signs[signs == 0] = 1.0
    pca.components_ = comps * signs[:, None]
