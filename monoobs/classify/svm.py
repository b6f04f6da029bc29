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

The vote, the modes and ``score`` are :class:`monoobs.classify.base.VoteClassifier`'s; model
files are :mod:`monoobs.classify.modelfile`.
"""

from __future__ import annotations

from collections.abc import Mapping
from numbers import Integral, Real
from typing import Any

import numpy as np
from scipy.special import expit
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import GroupKFold, StratifiedKFold, cross_val_predict
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC
from sklearn.utils.metaestimators import available_if
from sklearn.utils.validation import check_is_fitted, validate_data

from monoobs.classify.base import VoteClassifier

__all__ = ["KERNELS", "CellClassifier", "kernel_matrix"]

KERNELS = ("sigmoid", "rbf", "linear")
_BLOCK_ELEMENTS = 1 << 22


# --------------------------------------------------------------------------------------------
# kernels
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


# --------------------------------------------------------------------------------------------
# the estimator
# --------------------------------------------------------------------------------------------
class CellClassifier(VoteClassifier):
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
    search_results : dict or None, default=None
        How the hyper-parameters were chosen (``best_params``, ``best_score``, ``context``),
        as :func:`monoobs.training.train_model` records it; not used by ``fit`` or ``predict``.
    smoothing : dict or None, default=None
        MRF weights ``{"spatial", "temporal", ...}`` tuned for this model
        (:func:`monoobs.training.tune_smoothing_weights`), read by
        :func:`monoobs.training.smoothing_weights` when predictions are smoothed; ``None``: the
        defaults of :func:`monoobs.smooth.smooth_scores`.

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
                 max_iter: int = -1, cache_size: float = 200.0,
                 search_results: Mapping[str, Any] | None = None,
                 smoothing: Mapping[str, Any] | None = None):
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
        self.search_results = search_results
        self.smoothing = smoothing

    # -- validation ---------------------------------------------------------------------------
    def _check_params(self) -> None:
        if self.kernel not in KERNELS:
            raise ValueError(f"kernel must be one of {KERNELS}, got {self.kernel!r}")
        self._check_vote_params()
        if not isinstance(self.C, Real) or not self.C > 0:
            raise ValueError(f"C must be a positive number, got {self.C!r}")
        if isinstance(self.gamma, str):
            if self.gamma not in ("scale", "auto"):
                raise ValueError(f"gamma must be 'scale', 'auto' or a positive number, got {self.gamma!r}")
        elif not isinstance(self.gamma, Real) or not self.gamma > 0:
            raise ValueError(f"gamma must be 'scale', 'auto' or a positive number, got {self.gamma!r}")
        if not isinstance(self.coef0, Real):
            raise ValueError(f"coef0 must be a number, got {self.coef0!r}")
        if not isinstance(self.calibration_cv, Integral) or self.calibration_cv < 2:
            raise ValueError(f"calibration_cv must be an integer >= 2, got {self.calibration_cv!r}")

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
        X, y, groups, n_dropped = self._prepare_fit(X, y, groups)
        weights = None
        if isinstance(self.class_weight, Mapping):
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
        self.training_summary_ = self._summary(
            y, n_dropped, groups, n_support_vectors=int(len(self.support_vectors_)))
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
