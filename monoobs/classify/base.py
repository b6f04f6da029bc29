"""The per-class vote scheme shared by every cell classifier (paper, sections III.C and IV).

One binary model per class ``k`` ("class k vs the rest") gives a decision value ``d_k(x)``
(positive = the model claims the cell).  The label is the **max vote**
``argmax_k d_k(x)``; with the **unknown rule** a cell no model claims
(``max_k d_k(x) <= unknown_threshold``) is :data:`monoobs.labels.UNKNOWN`.

:class:`VoteClassifier` holds what the learners share: the targets and their modes
(``wall_object``, ``four``, ``labels``), the checks of the shared parameters, the prologue of
``fit`` (validate, map the targets, drop unlabelled rows, find the classes),
:meth:`~VoteClassifier.predict` from ``decision_function``, :meth:`~VoteClassifier.score` and
the training summary recorded in model files.  A learner (:mod:`monoobs.classify.svm`,
:mod:`monoobs.classify.boost`) adds its own parameters, its binary models and
``decision_function``.
"""

from __future__ import annotations

from collections.abc import Mapping
from numbers import Real
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

from monoobs.labels import (
    ANNOTATION_LABELS,
    OBJECT,
    UNKNOWN,
    UNLABELLED,
    collapse_wall_object,
    label_name,
)

__all__ = ["MODES", "VoteClassifier", "vote"]

MODES = ("wall_object", "four", "labels")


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


class VoteClassifier(ClassifierMixin, BaseEstimator):
    """Base of the per-class max-vote classifiers; not used on its own.

    Subclasses define ``__init__`` (storing at least ``class_weight``, ``mode`` and
    ``unknown_threshold``), ``_check_params`` (calling :meth:`_check_vote_params`), ``fit``
    (starting with :meth:`_prepare_fit`) and ``decision_function``.
    """

    mode: str
    unknown_threshold: float | None
    class_weight: None | str | Mapping
    search_results: Mapping[str, Any] | None
    smoothing: Mapping[str, Any] | None
    object_threshold: float

    def __setstate__(self, state: dict[str, Any]) -> None:
        # model files written before the training record became parameters carried it as
        # ``search_results_`` / ``smoothing_`` attributes, set from outside ``fit``
        state = dict(state)
        state.setdefault("search_results", state.pop("search_results_", None))
        state.setdefault("smoothing", state.pop("smoothing_", None))
        state.setdefault("object_threshold", 0.0)  # files from before the operating point
        super().__setstate__(state)

    # -- validation ---------------------------------------------------------------------------
    def _check_vote_params(self) -> None:
        """Check the parameters of the vote scheme (``mode``, ``unknown_threshold``,
        ``class_weight``)."""
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.unknown_threshold is not None and not (
            isinstance(self.unknown_threshold, Real) and np.isfinite(self.unknown_threshold)
        ):
            raise ValueError(f"unknown_threshold must be a finite number or None, got {self.unknown_threshold!r}")
        if not (self.class_weight is None or self.class_weight == "balanced"
                or isinstance(self.class_weight, Mapping)):
            raise ValueError(f"class_weight must be None, 'balanced' or a dict, got {self.class_weight!r}")

    def _check_params(self) -> None:
        self._check_vote_params()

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

    # -- the prologue of fit ------------------------------------------------------------------
    def _prepare_fit(self, X, y, groups=None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, int]:
        """Validate ``X, y``, map the targets, drop unlabelled rows and set ``classes_``.

        Returns
        -------
        (X, y, groups, n_dropped)
            The labelled rows (``groups`` cut to them when given) and how many were dropped.

        Raises
        ------
        ValueError
            Fewer than two classes; an unknown rule with non-numeric classes or with the
            ``UNKNOWN`` code among them; ``class_weight`` keys that are not classes.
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
                f"{type(self).__name__} needs at least two classes in the labelled rows, "
                f"got one class {self.classes_.tolist()}"
            )
        if self.unknown_threshold is not None and (
            self.classes_.dtype.kind not in "iuf" or UNKNOWN in self.classes_
        ):
            raise ValueError(
                f"unknown_threshold needs numeric classes without the UNKNOWN code {UNKNOWN}; "
                "pass unknown_threshold=None"
            )
        if isinstance(self.class_weight, Mapping):
            extra = set(self.class_weight) - set(self.classes_.tolist())
            if extra:
                raise ValueError(f"class_weight has keys {sorted(extra, key=str)} that are not "
                                 f"classes {self.classes_.tolist()}")
        return X, y, groups, n_dropped

    def _summary(self, y: np.ndarray, n_dropped: int, groups: np.ndarray | None,
                 **extra: Any) -> dict[str, Any]:
        """The ``training_summary_`` recorded in model files: rows, rows per class, groups."""
        counts = {str(label_name(c)) if self.mode != "labels" else str(c): int((y == c).sum())
                  for c in self.classes_}
        return {"n_rows": int(len(y)), "n_unlabelled_dropped": n_dropped,
                "class_counts": counts,
                "n_groups": None if groups is None else int(len(np.unique(groups))), **extra}

    # -- the operating point ------------------------------------------------------------------
    def _shift_object(self, decision: np.ndarray) -> np.ndarray:
        """Apply the ``object_threshold`` operating point to decision values.

        The object's *margin* is ``m = d_object - max_{k != object} d_k``; the max vote calls a
        cell object when ``m > 0``.  With ``object_threshold = t`` the object column moves down
        by ``t / 2`` and every other column up by ``t / 2``, so the vote calls a cell object
        exactly when ``m > t`` (``t < 0``: more objects, higher object recall).  Symmetric, so
        a two-class model's unknown band does not widen.  ``t = 0`` (or a model without an
        object class) returns the values unchanged.
        """
        t = float(getattr(self, "object_threshold", 0.0) or 0.0)
        classes = getattr(self, "classes_", None)
        if t == 0.0 or classes is None or self.mode == "labels" or OBJECT not in classes:
            return decision
        out = np.array(decision, dtype=np.float64, copy=True)
        is_obj = np.asarray(classes) == OBJECT
        out[:, is_obj] -= t / 2.0
        out[:, ~is_obj] += t / 2.0
        return out

    def object_margin(self, decision: np.ndarray) -> np.ndarray:
        """The object's margin ``d_object - max_{k != object} d_k`` of raw decision values
        (before :meth:`_shift_object`); the quantity ``object_threshold`` is a threshold on."""
        decision = np.asarray(decision, dtype=np.float64)
        is_obj = np.asarray(self.classes_) == OBJECT
        if not is_obj.any():
            raise ValueError("the classifier has no object class")
        return decision[:, is_obj][:, 0] - decision[:, ~is_obj].max(axis=1)

    # -- prediction ---------------------------------------------------------------------------
    def decision_function(self, X) -> np.ndarray:
        """Per-class decision values, ``(n_cells, n_classes)``; positive = the model claims
        the cell."""
        raise NotImplementedError

    #: the fitted surface model of the surface split (:mod:`monoobs.classify.surfaces`), set
    #: by :func:`monoobs.training.train_model` for recipes with ``"surfaces"``; ``None``: none
    surfaces_: Any = None

    def predict(self, X) -> np.ndarray:
        """Label per cell by the max vote; ``UNKNOWN`` (4) where no model claims the cell; with
        a surface model, wall cells named wall, floor or ceiling (:meth:`surface_labels`)."""
        from monoobs.classify.surfaces import split_walls

        return split_walls(self.labels_from_decision(self.decision_function(X)),
                           self.surface_labels(X))

    def surface_labels(self, X) -> np.ndarray | None:
        """The surface model's answer (wall, floor or ceiling) for every row of ``X``, or
        ``None`` when the classifier has no surface model
        (:func:`monoobs.classify.surfaces.split_walls` applies it to the wall cells)."""
        model = getattr(self, "surfaces_", None)
        if model is None or self.mode != "wall_object":
            return None
        return np.asarray(model.predict(X))

    def labels_from_decision(self, decision: np.ndarray) -> np.ndarray:
        """:meth:`predict` from decision values already computed (``decision_function(X)``),
        so a caller that needs both pays for the decision values once."""
        check_is_fitted(self)
        return vote(np.asarray(decision), self.classes_, unknown_threshold=self.unknown_threshold)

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
        if self.mode == "wall_object":  # a surface split names walls; the target does not
            pred = collapse_wall_object(pred)
        w = None if sample_weight is None else np.asarray(sample_weight, dtype=float)[keep]
        return float(np.average(pred[keep] == y[keep], weights=w))

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.input_tags.sparse = False
        tags.classifier_tags.multi_class = True
        return tags
