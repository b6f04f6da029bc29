"""Cell classification: one binary SVM per class, a max vote, and an unknown label.

The paper (section III.C) trains "a binary SVM model for each class type" with a sigmoid
(tanh) kernel and marks each region "based on max vote prediction between wall and object"
(section IV).  :class:`CellClassifier` does exactly that on per-cell feature rows:

1. scale every feature to zero mean, unit variance (``StandardScaler``);
2. for each class ``k`` fit a binary ``SVC`` "class k vs the rest", giving a decision value
   ``d_k(x)`` (positive = the model claims the cell);
3. **max vote**: the label is the class whose model has the largest decision value;
4. **unknown rule**: if no model claims the cell, i.e. ``max_k d_k(x) <= unknown_threshold``,
   the label is :data:`monoobs.labels.UNKNOWN`.  ``unknown_threshold=None`` switches the rule
   off (pure max vote).

Prediction does not call ``SVC.decision_function``: the fitted support vectors of all per-class
models are merged into one set and the decision values of every cell come from one kernel
matrix and one matrix product (``K(X, SV) @ dual_coef + intercept``), equal to
``SVC.decision_function`` to rounding (the tests hold it to 1e-9).  ``docs/classify.md`` has
the timing.

Model files (:func:`save_model` / :func:`load_model`) are a JSON header followed by a pickle;
pickles run code when loaded, so **load only model files you trust** (your own).  The header
can be read safely with :func:`read_model_header` without unpickling anything.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import pickle
import platform
import time
import warnings
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from numbers import Integral, Real
from pathlib import Path
from typing import Any

import numpy as np
import scipy
import sklearn
from scipy.special import expit
from sklearn.base import BaseEstimator, ClassifierMixin, clone
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import GridSearchCV, GroupKFold, StratifiedKFold, cross_val_predict
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC
from sklearn.utils.metaestimators import available_if
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

import monoobs
from monoobs.labels import (
    ANNOTATION_LABELS,
    OBJECT,
    UNKNOWN,
    UNLABELLED,
    WALL,
    collapse_wall_object,
    label_name,
)

__all__ = [
    "FORMAT_VERSION",
    "CellClassifier",
    "ModelError",
    "benchmark_decision",
    "grouped_search",
    "kernel_matrix",
    "load_model",
    "read_model_header",
    "save_model",
    "vote",
]

KERNELS = ("sigmoid", "rbf", "linear")
_BLOCK_ELEMENTS = 1 << 22
MODES = ("wall_object", "four", "labels")


# --------------------------------------------------------------------------------------------
# kernels and the vote
# --------------------------------------------------------------------------------------------
def kernel_matrix(X: np.ndarray, Y: np.ndarray, *, kernel: str, gamma: float = 1.0,
                  coef0: float = 0.0, Y_sq_norms: np.ndarray | None = None) -> np.ndarray:
    """The kernel matrix ``K[i, j] = k(X[i], Y[j])`` as libsvm defines the kernels.

    * ``linear``: ``<x, y>``
    * ``sigmoid``: ``tanh(gamma <x, y> + coef0)`` (the paper's kernel)
    * ``rbf``: ``exp(-gamma ||x - y||^2)``, with ``||x - y||^2`` expanded as
      ``||x||^2 + ||y||^2 - 2 <x, y>`` (clipped at 0) so the whole matrix is one BLAS product.

    Parameters
    ----------
    X : ndarray, shape (n, d)
    Y : ndarray, shape (m, d)
    kernel : {"sigmoid", "rbf", "linear"}
    gamma, coef0 : float
    Y_sq_norms : ndarray, shape (m,), optional
        Precomputed ``(Y ** 2).sum(1)`` for ``rbf``.

    Returns
    -------
    ndarray, shape (n, m)
    """
    dot = X @ Y.T
    if kernel == "linear":
        return dot
    if kernel == "sigmoid":
        return np.tanh(gamma * dot + coef0, out=dot)
    if kernel == "rbf":
        yy = (Y * Y).sum(axis=1) if Y_sq_norms is None else Y_sq_norms
        sq = (X * X).sum(axis=1)[:, None] + yy[None, :] - 2.0 * dot
        np.maximum(sq, 0.0, out=sq)
        return np.exp(-gamma * sq, out=sq)
    raise ValueError(f"kernel must be one of {KERNELS}, got {kernel!r}")


def vote(decision: np.ndarray, classes: np.ndarray, *,
         unknown_threshold: float | None = 0.0) -> np.ndarray:
    """Max vote between per-class decision values, with the unknown rule.

    Parameters
    ----------
    decision : ndarray, shape (n, n_classes)
        ``decision[i, k]`` is the value of the "class k vs rest" model on cell ``i``.
    classes : ndarray, shape (n_classes,)
        Label of each column.
    unknown_threshold : float or None
        A model *claims* a cell when its decision value is ``> unknown_threshold``.  A cell no
        model claims (``max_k decision[i, k] <= unknown_threshold``) is ``UNKNOWN``.
        ``None``: never unknown.  Ties between columns go to the first column.

    Returns
    -------
    ndarray, shape (n,)
    """
    decision = np.asarray(decision, dtype=np.float64)
    if decision.ndim != 2 or decision.shape[1] != len(classes):
        raise ValueError(
            f"decision must have shape (n, {len(classes)}), got {decision.shape}"
        )
    labels = np.asarray(classes)[np.argmax(decision, axis=1)]
    if unknown_threshold is not None:
        labels = labels.copy()
        labels[decision.max(axis=1) <= unknown_threshold] = UNKNOWN
    return labels


# --------------------------------------------------------------------------------------------
# the estimator
# --------------------------------------------------------------------------------------------
class CellClassifier(ClassifierMixin, BaseEstimator):
    """Per-class binary SVMs with a max vote and an unknown label (the paper's scheme).

    Parameters
    ----------
    kernel : {"sigmoid", "rbf", "linear"}, default="sigmoid"
        SVM kernel; the paper uses sigmoid (tanh).
    C : float > 0, default=1.0
        SVM soft-margin penalty.
    gamma : {"scale", "auto"} or float > 0, default="scale"
        Kernel coefficient.  ``"scale"`` is ``1 / (n_features * var(X_scaled))`` (1/n_features
        for non-constant scaled features), ``"auto"`` is ``1 / n_features``; the resolved value
        is ``gamma_``.
    coef0 : float, default=0.0
        Additive term of the sigmoid kernel.
    class_weight : None, "balanced" or dict, default=None
        ``"balanced"`` reweights each binary model by its positive/negative frequencies; a dict
        ``{label: weight}`` (labels after the mode's mapping) weights each training cell by the
        weight of its own class.
    mode : {"wall_object", "four", "labels"}, default="wall_object"
        ``"wall_object"``: the paper's two classes, floor and ceiling counted as wall
        (``classes_ = [WALL, OBJECT]``).  ``"four"``: wall, floor, ceiling, object.  In both,
        ``y`` must hold codes 0..3 or 255 (unlabelled; dropped).  ``"labels"``: one model per
        distinct value of ``y`` as given (any labels; 255 is still dropped from integer ``y``).
    unknown_threshold : float or None, default=0.0
        See :func:`vote`.  With two classes the wall and object models are mirror images
        (``d_object ~ -d_wall``), so only a positive threshold makes unknowns: the cells within
        the margin band ``|d| <= threshold``.
    probability : bool, default=False
        Fit a Platt (sigmoid) calibration of each model's decision value on out-of-fold values
        so :meth:`predict_proba` is available.
    calibration_cv : int >= 2, default=3
        Folds for the calibration (``GroupKFold`` when ``fit`` gets ``groups``, else
        ``StratifiedKFold``).
    tol, max_iter, cache_size
        Passed to each ``SVC``.

    Attributes
    ----------
    classes_ : ndarray, shape (n_classes,)
    scaler_ : StandardScaler
    gamma_ : float
    estimators_ : list of SVC
        ``estimators_[k]`` is "classes_[k] vs rest" (positive class 1).
    support_vectors_ : ndarray, shape (n_sv, n_features)
        Union of the support vectors of all models, in scaled feature space.
    dual_coef_ : ndarray, shape (n_sv, n_classes)
        Column ``k`` holds model ``k``'s dual coefficients (0 where a vector is not one of its
        support vectors).
    intercept_ : ndarray, shape (n_classes,)
    n_iter_ : ndarray, shape (n_classes,)
        Solver iterations of each model.
    calibration_ : ndarray, shape (n_classes, 2) or None
        Platt slope and intercept per model: ``p_k = expit(a_k d_k + b_k)``.
    training_summary_ : dict
        Rows used, unlabelled rows dropped, rows per class (recorded in model files).
    n_features_in_, feature_names_in_
    """

    def __init__(self, *, kernel: str = "sigmoid", C: float = 1.0, gamma: str | float = "scale",
                 coef0: float = 0.0, class_weight: None | str | Mapping = None,
                 mode: str = "wall_object", unknown_threshold: float | None = 0.0,
                 probability: bool = False, calibration_cv: int = 3, tol: float = 1e-3,
                 max_iter: int = -1, cache_size: float = 200.0):
        self.kernel = kernel
        self.C = C
        self.gamma = gamma
        self.coef0 = coef0
        self.class_weight = class_weight
        self.mode = mode
        self.unknown_threshold = unknown_threshold
        self.probability = probability
        self.calibration_cv = calibration_cv
        self.tol = tol
        self.max_iter = max_iter
        self.cache_size = cache_size

    # -- validation ---------------------------------------------------------------------------
    def _check_params(self) -> None:
        if self.kernel not in KERNELS:
            raise ValueError(f"kernel must be one of {KERNELS}, got {self.kernel!r}")
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if not isinstance(self.C, Real) or not self.C > 0:
            raise ValueError(f"C must be a positive number, got {self.C!r}")
        if isinstance(self.gamma, str):
            if self.gamma not in ("scale", "auto"):
                raise ValueError(f"gamma must be 'scale', 'auto' or a positive number, got {self.gamma!r}")
        elif not isinstance(self.gamma, Real) or not self.gamma > 0:
            raise ValueError(f"gamma must be 'scale', 'auto' or a positive number, got {self.gamma!r}")
        if not isinstance(self.coef0, Real):
            raise ValueError(f"coef0 must be a number, got {self.coef0!r}")
        if self.unknown_threshold is not None and not (
            isinstance(self.unknown_threshold, Real) and np.isfinite(self.unknown_threshold)
        ):
            raise ValueError(f"unknown_threshold must be a finite number or None, got {self.unknown_threshold!r}")
        if not (self.class_weight is None or self.class_weight == "balanced"
                or isinstance(self.class_weight, Mapping)):
            raise ValueError(f"class_weight must be None, 'balanced' or a dict, got {self.class_weight!r}")
        if not isinstance(self.calibration_cv, Integral) or self.calibration_cv < 2:
            raise ValueError(f"calibration_cv must be an integer >= 2, got {self.calibration_cv!r}")

    def _target(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Map ``y`` by the mode; return (mapped y, keep mask of labelled rows)."""
        if y.dtype.kind in "iuf":
            keep = y != UNLABELLED
        else:
            keep = np.ones(len(y), dtype=bool)
        if self.mode == "labels":
            return y, keep
        if y.dtype.kind not in "iuf":
            raise ValueError(f"mode={self.mode!r} needs integer label codes, got dtype {y.dtype}")
        bad = keep & ~np.isin(y, ANNOTATION_LABELS)
        if bad.any():
            vals = np.unique(y[bad])[:5].tolist()
            raise ValueError(f"labels {vals} are not cell codes 0..3 (wall, floor, ceiling, object) or 255")
        y = y.astype(np.int64)
        if self.mode == "wall_object":
            y = collapse_wall_object(y)
        return y, keep

    # -- fitting ------------------------------------------------------------------------------
    def _svc(self, class_weight: Any = None) -> SVC:
        return SVC(kernel=self.kernel, C=float(self.C), gamma=self.gamma_, coef0=float(self.coef0),
                   class_weight=class_weight, tol=self.tol, max_iter=self.max_iter,
                   cache_size=self.cache_size)

    def fit(self, X, y, groups=None):
        """Fit one binary SVM per class on the labelled rows of ``X``.

        Parameters
        ----------
        X : array-like, shape (n_cells, n_features)
        y : array-like, shape (n_cells,)
            Cell labels; 255 (unlabelled) rows are dropped.
        groups : array-like, shape (n_cells,), optional
            Video / set id per row; only used to group the calibration folds.

        Returns
        -------
        self
        """
        self._check_params()
        X, y = validate_data(self, X, y, dtype=np.float64)
        check_classification_targets(y)
        y, keep = self._target(y)
        n_dropped = int((~keep).sum())
        X, y = X[keep], y[keep]
        if groups is not None:
            groups = np.asarray(groups)
            if groups.shape != keep.shape:
                raise ValueError(f"groups has {len(groups)} rows but X has {len(keep)}")
            groups = groups[keep]
        self.classes_ = np.unique(y)
        if len(self.classes_) < 2:
            raise ValueError(
                "CellClassifier needs at least two classes in the labelled rows, "
                f"got one class {self.classes_.tolist()}"
            )
        if self.unknown_threshold is not None and (
            self.classes_.dtype.kind not in "iuf" or UNKNOWN in self.classes_
        ):
            raise ValueError(
                f"unknown_threshold needs numeric classes without the UNKNOWN code {UNKNOWN}; "
                "pass unknown_threshold=None"
            )
        weights = None
        if isinstance(self.class_weight, Mapping):
            extra = set(self.class_weight) - set(self.classes_.tolist())
            if extra:
                raise ValueError(f"class_weight has keys {sorted(extra, key=str)} that are not classes {self.classes_.tolist()}")
            weights = np.array([float(self.class_weight.get(c, 1.0)) for c in y.tolist()])

        self.scaler_ = StandardScaler().fit(X)
        Xs = self.scaler_.transform(X)
        if self.gamma == "scale":
            var = Xs.var()
            self.gamma_ = 1.0 / (Xs.shape[1] * var) if var > 0 else 1.0
        elif self.gamma == "auto":
            self.gamma_ = 1.0 / Xs.shape[1]
        else:
            self.gamma_ = float(self.gamma)
        cw = "balanced" if self.class_weight == "balanced" else None

        self.estimators_ = []
        for c in self.classes_:
            yb = (y == c).astype(np.int64)
            self.estimators_.append(self._svc(cw).fit(Xs, yb, sample_weight=weights))
        self.n_iter_ = np.array([e.n_iter_[0] for e in self.estimators_])
        self._merge_support_vectors(Xs)

        self.calibration_ = None
        if self.probability:
            self.calibration_ = self._calibrate(X, y, groups, cw)
        counts = {str(label_name(c)) if self.mode != "labels" else str(c): int((y == c).sum())
                  for c in self.classes_}
        self.training_summary_ = {"n_rows": int(len(y)), "n_unlabelled_dropped": n_dropped,
                                  "class_counts": counts,
                                  "n_groups": None if groups is None else int(len(np.unique(groups))),
                                  "n_support_vectors": int(len(self.support_vectors_))}
        return self

    def _merge_support_vectors(self, Xs: np.ndarray) -> None:
        idx = np.unique(np.concatenate([e.support_ for e in self.estimators_]))
        self.support_vectors_ = np.ascontiguousarray(Xs[idx])
        self.dual_coef_ = np.zeros((len(idx), len(self.estimators_)))
        for k, e in enumerate(self.estimators_):
            self.dual_coef_[np.searchsorted(idx, e.support_), k] = e.dual_coef_[0]
        self.intercept_ = np.array([e.intercept_[0] for e in self.estimators_])
        self._sv_sq_norms = (self.support_vectors_ ** 2).sum(axis=1)

    def _calibrate(self, X, y, groups, cw) -> np.ndarray:
        """Platt scaling of each model on out-of-fold decision values (unscaled X, so the
        scaler is refitted inside each fold)."""
        out = np.zeros((len(self.classes_), 2))
        for k, c in enumerate(self.classes_):
            yb = (y == c).astype(np.int64)
            if groups is not None and len(np.unique(groups)) >= 2:
                cv = GroupKFold(min(self.calibration_cv, len(np.unique(groups))))
            else:
                n = min(self.calibration_cv, int(np.bincount(yb).min()))
                if n < 2:
                    raise ValueError(f"probability=True needs >= 2 rows of every class; class {c!r} is too small")
                cv = StratifiedKFold(n)
            pipe = make_pipeline(StandardScaler(), self._svc(cw))
            d = cross_val_predict(pipe, X, yb, cv=cv, groups=groups, method="decision_function")
            lr = LogisticRegression(C=1e4).fit(d.reshape(-1, 1), yb)
            out[k] = lr.coef_[0, 0], lr.intercept_[0]
        return out

    # -- prediction ---------------------------------------------------------------------------
    def decision_function(self, X) -> np.ndarray:
        """Per-class decision values, ``(n_cells, n_classes)``, by one kernel product.

        Equal to ``[e.decision_function(scaler_.transform(X)) for e in estimators_]`` stacked
        as columns, to floating-point rounding.  Large inputs go through in row blocks so the
        kernel matrix never exceeds about 4M entries (32 MB).
        """
        check_is_fitted(self)
        X = validate_data(self, X, dtype=np.float64, reset=False)
        Xs = self.scaler_.transform(X)
        out = np.empty((len(Xs), len(self.classes_)))
        # rows in blocks so the kernel matrix stays near _BLOCK_ELEMENTS floats (32 MB)
        step = max(1, _BLOCK_ELEMENTS // max(1, len(self.support_vectors_)))
        for i in range(0, len(Xs), step):
            K = kernel_matrix(Xs[i:i + step], self.support_vectors_, kernel=self.kernel,
                              gamma=self.gamma_, coef0=float(self.coef0),
                              Y_sq_norms=self._sv_sq_norms)
            out[i:i + step] = K @ self.dual_coef_ + self.intercept_
        return out

    def predict(self, X) -> np.ndarray:
        """Label per cell by the max vote; ``UNKNOWN`` (4) where no model claims the cell."""
        return self.labels_from_decision(self.decision_function(X))

    def labels_from_decision(self, decision: np.ndarray) -> np.ndarray:
        """:meth:`predict` from decision values already computed (``decision_function(X)``),
        so a caller that needs both pays for the kernel product once."""
        check_is_fitted(self)
        return vote(np.asarray(decision), self.classes_, unknown_threshold=self.unknown_threshold)

    @available_if(lambda self: self.probability)
    def predict_proba(self, X) -> np.ndarray:
        """Calibrated class probabilities, ``(n_cells, n_classes)``, rows summing to 1.

        Each model's Platt probability ``expit(a_k d_k + b_k)`` is normalised over the classes
        (the one-vs-rest normalisation of ``OneVsRestClassifier``).
        """
        check_is_fitted(self)
        cal = self.calibration_
        if cal is None:  # fitted with probability=False, then set_params(probability=True)
            raise AttributeError("predict_proba needs a model fitted with probability=True")
        d = self.decision_function(X)
        p = expit(d * cal[:, 0] + cal[:, 1])
        s = p.sum(axis=1, keepdims=True)
        return np.divide(p, s, out=np.full_like(p, 1.0 / p.shape[1]), where=s > 0)

    @available_if(lambda self: self.probability)
    def predict_log_proba(self, X) -> np.ndarray:
        """``log(predict_proba(X))``."""
        with np.errstate(divide="ignore"):
            return np.log(self.predict_proba(X))

    def score(self, X, y, sample_weight=None) -> float:
        """Fraction of labelled cells predicted right, targets mapped by the mode.

        Unlabelled (255) rows are ignored and an ``UNKNOWN`` prediction counts as wrong, so in
        ``wall_object`` mode this is ``1 - misclassification_pct / 100`` of
        :mod:`monoobs.evaluate`.
        """
        y = np.asarray(y)
        y, keep = self._target(y)
        if not keep.any():
            raise ValueError("score needs at least one labelled row")
        pred = self.predict(X)
        w = None if sample_weight is None else np.asarray(sample_weight, dtype=float)[keep]
        return float(np.average(pred[keep] == y[keep], weights=w))

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.sparse = False
        tags.classifier_tags.multi_class = True
        return tags


# --------------------------------------------------------------------------------------------
# grouped hyper-parameter search
# --------------------------------------------------------------------------------------------
def grouped_search(X, y, groups, param_grid: Mapping | Sequence[Mapping], *,
                   estimator: BaseEstimator | None = None, n_splits: int = 5,
                   scoring: Any = None, n_jobs: int | None = None, refit: bool = True,
                   verbose: int = 0) -> GridSearchCV:
    """Grid search with folds grouped by video / set: no group is split across folds.

    Parameters
    ----------
    X, y : per-cell features and labels (255 rows are dropped by ``CellClassifier``)
    groups : array-like, shape (n_cells,)
        Video / set id of each row; every row of a group lands in the same fold.
    param_grid : dict or list of dicts
        As for ``GridSearchCV`` (names of ``estimator``'s parameters).
    estimator : default ``CellClassifier()``
        Any estimator or ``Pipeline``.
    n_splits : int
        Folds, capped at the number of groups (leave-one-video-out when that is smaller).
    scoring : default the estimator's ``score`` (for ``CellClassifier``: accuracy with
        unknown counted wrong, unlabelled rows ignored)

    Returns
    -------
    GridSearchCV
        Fitted; ``cv_results_``, ``best_params_`` and (``refit=True``) ``best_estimator_``.
    """
    groups = np.asarray(groups)
    n_groups = len(np.unique(groups))
    if n_groups < 2:
        raise ValueError(f"grouped_search needs at least 2 groups (videos/sets), got {n_groups}")
    if len(groups) != len(y):
        raise ValueError(f"groups has {len(groups)} rows but y has {len(y)}")
    search = GridSearchCV(CellClassifier() if estimator is None else clone(estimator), param_grid,
                          cv=GroupKFold(min(int(n_splits), n_groups)), scoring=scoring,
                          n_jobs=n_jobs, refit=refit, verbose=verbose, error_score="raise")
    return search.fit(X, y, groups=groups)


# --------------------------------------------------------------------------------------------
# model files
# --------------------------------------------------------------------------------------------
FORMAT_VERSION = 1
MAGIC = b"MONOOBS-MODEL\n"


class ModelError(ValueError):
    """A model file that cannot be used: not a model, wrong version, corrupt, wrong layout."""


def _jsonable(value: Any) -> Any:
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, Integral):
        return int(value)
    if isinstance(value, Real):
        return float(value)
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [_jsonable(v) for v in value]
    return repr(value)


def _monoobs_version() -> str:
    # under some import paths (setuptools' editable finder) ``monoobs`` loads as a namespace
    # package without running ``__init__``, so fall back to the installed metadata
    v = getattr(monoobs, "__version__", None)
    if v is None:
        try:
            v = importlib.metadata.version("monoobs")
        except importlib.metadata.PackageNotFoundError:
            v = "unknown"
    return str(v)


def _final_step(model: Any) -> Any:
    steps = getattr(model, "steps", None)
    return steps[-1][1] if steps else model


def save_model(model: BaseEstimator, path: str | os.PathLike, *,
               metadata: Mapping[str, Any] | None = None,
               feature_names: Sequence[str] | None = None) -> Path:
    """Write a fitted model with a JSON header: format version, feature layout, parameters,
    library versions and a training summary.

    File layout: ``MONOOBS-MODEL\\n``, the header length in bytes as ASCII digits and ``\\n``,
    the UTF-8 JSON header, then the pickled model.  The header records the payload's SHA-256.
    The file is written to a temporary name and renamed, so a crash never leaves half a model.

    Parameters
    ----------
    model : fitted estimator (``CellClassifier``, a ``Pipeline``, ...)
    path : destination
    metadata : dict, optional
        Free-form JSON-able facts to keep (training sets, notes); stored under ``metadata``.
    feature_names : sequence of str, optional
        Column names of ``X``; default ``model.feature_names_in_`` if the model has them.

    Returns
    -------
    Path
    """
    check_is_fitted(model)
    path = Path(path)
    n_features = getattr(model, "n_features_in_", None)
    if feature_names is None and hasattr(model, "feature_names_in_"):
        feature_names = [str(n) for n in model.feature_names_in_]
    if feature_names is not None:
        feature_names = [str(n) for n in feature_names]
        if n_features is not None and len(feature_names) != n_features:
            raise ValueError(
                f"feature_names has {len(feature_names)} names but the model was fitted on {n_features} features"
            )
        n_features = len(feature_names)
    payload = pickle.dumps(model, protocol=pickle.HIGHEST_PROTOCOL)
    final = _final_step(model)
    header = {
        "format": "monoobs-model",
        "format_version": FORMAT_VERSION,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "estimator": f"{type(model).__module__}.{type(model).__qualname__}",
        "params": _jsonable(model.get_params(deep=False)),
        "classes": _jsonable(getattr(final, "classes_", None)),
        "n_features": None if n_features is None else int(n_features),
        "feature_names": feature_names,
        "training": _jsonable(getattr(final, "training_summary_", None)),
        "versions": {"monoobs": _monoobs_version(), "numpy": np.__version__,
                     "scipy": scipy.__version__, "sklearn": sklearn.__version__,
                     "python": platform.python_version()},
        "metadata": _jsonable(dict(metadata or {})),
        "payload_sha256": hashlib.sha256(payload).hexdigest(),
        "payload_bytes": len(payload),
    }
    head = json.dumps(header, sort_keys=True).encode("utf-8")
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(MAGIC + str(len(head)).encode("ascii") + b"\n" + head + payload)
    os.replace(tmp, path)
    return path


def _read(path: Path) -> tuple[dict, bytes]:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ModelError(f"{path}: no such model file") from None
    except OSError as e:
        raise ModelError(f"{path}: cannot read model file ({e.strerror})") from None
    if not data.startswith(MAGIC):
        raise ModelError(f"{path}: not a monoobs model file (no {MAGIC.strip().decode()} header)")
    rest = data[len(MAGIC):]
    line, sep, rest = rest.partition(b"\n")
    if not sep or not line.isdigit() or int(line) > len(rest):
        raise ModelError(f"{path}: corrupt model file (bad header length)")
    n = int(line)
    try:
        header = json.loads(rest[:n].decode("utf-8"))
        if not isinstance(header, dict):
            raise ValueError
    except ValueError:
        raise ModelError(f"{path}: corrupt model file (header is not valid JSON)") from None
    return header, rest[n:]


def read_model_header(path: str | os.PathLike) -> dict:
    """The JSON header of a model file, read without unpickling (safe on any file).

    Raises
    ------
    ModelError
        If the file is missing, not a model file or its header is corrupt.
    """
    return _read(Path(path))[0]


def load_model(path: str | os.PathLike, *,
               expected_feature_names: Sequence[str] | None = None) -> Any:
    """Load a model written by :func:`save_model`.

    **Trust**: the payload is a pickle, which can run arbitrary code; load only files you
    trust.  Every check that needs no unpickling (magic, header, format version, checksum,
    feature layout) runs first.

    Parameters
    ----------
    path : model file
    expected_feature_names : sequence of str, optional
        The feature layout the caller will feed; a model recorded with other names, order or
        count is refused.

    Returns
    -------
    the fitted estimator; its header is attached as ``model_header_`` when possible

    Raises
    ------
    ModelError
        One line naming the file and the problem.
    """
    path = Path(path)
    header, payload = _read(path)
    if header.get("format") != "monoobs-model":
        raise ModelError(f"{path}: not a monoobs model file (header format {header.get('format')!r})")
    version = header.get("format_version")
    if version != FORMAT_VERSION:
        raise ModelError(
            f"{path}: model format version {version!r} is not supported "
            f"(this monoobs {_monoobs_version()} reads version {FORMAT_VERSION}); re-train the model"
        )
    if hashlib.sha256(payload).hexdigest() != header.get("payload_sha256"):
        raise ModelError(f"{path}: corrupt model file (payload checksum mismatch)")
    if expected_feature_names is not None:
        _check_layout(path, header, [str(n) for n in expected_feature_names])
    saved = header.get("versions", {}).get("sklearn")
    if saved != sklearn.__version__:
        warnings.warn(f"{path}: model saved with scikit-learn {saved}, running {sklearn.__version__}",
                      UserWarning, stacklevel=2)
    try:
        model = pickle.loads(payload)
    except Exception as e:  # noqa: BLE001 - any unpickling failure is a bad model file
        raise ModelError(f"{path}: model payload cannot be loaded ({type(e).__name__}: {e})") from None
    try:
        model.model_header_ = header
    except AttributeError:
        pass
    return model


def _check_layout(path: Path, header: dict, expected: list[str]) -> None:
    names = header.get("feature_names")
    if names is None:
        raise ModelError(f"{path}: model records no feature names, so its layout cannot be checked")
    if names == expected:
        return
    if len(names) != len(expected):
        raise ModelError(
            f"{path}: feature layout differs: model has {len(names)} features, expected {len(expected)}"
        )
    i = next(i for i, (a, b) in enumerate(zip(names, expected, strict=True)) if a != b)
    raise ModelError(
        f"{path}: feature layout differs at column {i}: model has {names[i]!r}, expected {expected[i]!r}"
    )


# --------------------------------------------------------------------------------------------
# timing of the fast decision function
# --------------------------------------------------------------------------------------------
def benchmark_decision(*, n_cells: int = 48, n_train: int = 3800, n_features: int = 64,
                       kernel: str = "sigmoid", repeats: int = 200, seed: int = 0) -> dict:
    """Time :meth:`CellClassifier.decision_function` against ``SVC.decision_function``.

    Trains on ``n_train`` rows of noisy labels so nearly every row is a support vector, then
    times one frame's worth of cells (``n_cells``, 48 = a 640x480 frame of 80x80 cells).
    Run ``python -m monoobs.classify`` to print the figures.

    Returns
    -------
    dict
        ``n_support`` (merged), ``sklearn_ms`` (median of all per-class
        ``SVC.decision_function`` calls plus the scaling), ``fast_ms`` (median), their minima
        ``*_min_ms``, ``speedup`` (of the medians), ``max_abs_diff``, and the same for float32
        (``float32_max_abs_diff``) to show why float64 is kept.
    """
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n_train, n_features))
    y = np.where(X[:, 0] + 2.0 * rng.normal(size=n_train) > 0, OBJECT, WALL)
    clf = CellClassifier(kernel=kernel).fit(X, y)
    Xt = rng.normal(size=(n_cells, n_features))

    def ref():
        xs = clf.scaler_.transform(Xt)
        return np.stack([e.decision_function(xs) for e in clf.estimators_], axis=1)

    def timed(fn):
        fn()
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        return 1e3 * float(np.median(times)), 1e3 * float(np.min(times))

    (t_ref, t_ref_min), (t_fast, t_fast_min) = timed(ref), timed(lambda: clf.decision_function(Xt))
    exact = ref()
    xs32 = clf.scaler_.transform(Xt).astype(np.float32)
    k32 = kernel_matrix(xs32, clf.support_vectors_.astype(np.float32), kernel=kernel,
                        gamma=float(clf.gamma_), coef0=float(clf.coef0))
    d32 = k32 @ clf.dual_coef_.astype(np.float32) + clf.intercept_.astype(np.float32)
    return {"n_cells": n_cells, "n_features": n_features, "kernel": kernel,
            "n_support": int(len(clf.support_vectors_)),
            "n_support_per_model": [int(e.n_support_.sum()) for e in clf.estimators_],
            "sklearn_ms": t_ref, "fast_ms": t_fast, "speedup": t_ref / t_fast,
            "sklearn_min_ms": t_ref_min, "fast_min_ms": t_fast_min,
            "max_abs_diff": float(np.abs(clf.decision_function(Xt) - exact).max()),
            "float32_max_abs_diff": float(np.abs(d32 - exact).max())}


if __name__ == "__main__":  # pragma: no cover - prints the figures for docs/classify.md
    for k in KERNELS:
        print(json.dumps(benchmark_decision(kernel=k)))
