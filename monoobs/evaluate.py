"""Evaluation by the paper's metric (section IV) and the tables of its results.

The pictures and the markdown report built from these figures are :mod:`monoobs.report`.

Definitions (``docs/classify.md`` has the long form)
----------------------------------------------------
* **Scored cells**: labelled cells (truth != 255) of every ``every``-th frame of each video /
  set (default 50, as the paper checked "every 50th frame"): a frame is scored when
  ``(frame - first frame of its group) % every == 0``.
* **Percent misclassification** = (misclassified walls + misclassified objects) / total
  classifications x 100, with floor and ceiling counted as wall on both sides.  An ``UNKNOWN``
  prediction is a classification that is **not** right, so it counts as misclassified; the
  share of unknown predictions is reported separately as ``unknown_pct``.
* **Baselines**: the paper's random-choice baseline, 50 %; the majority-class baseline, the
  error of always answering the most frequent of wall / object (by default the majority of the
  scored truth itself; pass ``majority_label`` to use the training set's).
* **Object recall** = objects predicted object / true objects; **object precision** = true
  objects among cells predicted object (``None`` when a denominator is 0).
* **4-class accuracy** = cells whose prediction equals the 4-class truth (wall / floor /
  ceiling / object); unknown is wrong.  Only meaningful for ``mode="four"`` models.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from monoobs.labels import OBJECT, UNKNOWN, UNLABELLED, WALL, collapse_wall_object

__all__ = [
    "DEFAULT_EVERY",
    "PAPER_BASELINE_PCT",
    "Evaluation",
    "evaluate",
    "results_table",
    "scored_frames",
    "table_markdown",
]

PAPER_BASELINE_PCT = 50.0
#: the paper's scoring step: every 50th frame of a video is scored (section IV)
DEFAULT_EVERY = 50
TRUE_NAMES_4 = ("wall", "floor", "ceiling", "object")
PRED_NAMES_4 = ("wall", "floor", "ceiling", "object", "unknown")


def _ratio(num: float, den: float) -> float | None:
    return float(num) / float(den) if den else None


@dataclass(frozen=True)
class Evaluation:
    """Counts of one evaluation; every metric is derived from them, so evaluations pool.

    Attributes
    ----------
    confusion_4 : ndarray of int, shape (4, 5)
        Rows: true wall, floor, ceiling, object; columns: predicted wall, floor, ceiling,
        object, unknown.
    per_frame : list of dict
        ``{"group", "frame", "n", "wrong", "error_pct"}`` per scored frame (2-class error).
    majority_label : int or None
        Label of the majority baseline (None: the majority of this evaluation's truth).
    every : int
    """

    confusion_4: np.ndarray
    per_frame: list[dict] = field(default_factory=list)
    majority_label: int | None = None
    every: int = DEFAULT_EVERY

    @property
    def confusion_2(self) -> np.ndarray:
        """``(2, 3)``: rows true wall (incl. floor, ceiling), object; cols predicted wall,
        object, unknown."""
        c = self.confusion_4
        wall_rows, obj_row = c[:3].sum(axis=0), c[3]

        def cols(r):
            return [r[:3].sum(), r[3], r[4]]

        return np.array([cols(wall_rows), cols(obj_row)], dtype=np.int64)

    @property
    def n(self) -> int:
        """Total classifications (scored cells)."""
        return int(self.confusion_4.sum())

    @property
    def misclassification_pct(self) -> float | None:
        c = self.confusion_2
        wrong = c[0, 1] + c[0, 2] + c[1, 0] + c[1, 2]
        r = _ratio(wrong, self.n)
        return None if r is None else 100.0 * r

    @property
    def unknown_pct(self) -> float | None:
        r = _ratio(self.confusion_2[:, 2].sum(), self.n)
        return None if r is None else 100.0 * r

    @property
    def majority_baseline_pct(self) -> float | None:
        true = self.confusion_2.sum(axis=1)  # wall, object
        label = self.majority_label
        if label is None:
            label = WALL if true[0] >= true[1] else OBJECT
        right = true[0] if collapse_wall_object(np.array([label]))[0] == WALL else true[1]
        r = _ratio(self.n - right, self.n)
        return None if r is None else 100.0 * r

    @property
    def object_recall(self) -> float | None:
        c = self.confusion_2
        return _ratio(c[1, 1], c[1].sum())

    @property
    def object_precision(self) -> float | None:
        c = self.confusion_2
        return _ratio(c[1, 1], c[:, 1].sum())

    @property
    def wall_recall(self) -> float | None:
        c = self.confusion_2
        return _ratio(c[0, 0], c[0].sum())

    @property
    def accuracy_4(self) -> float | None:
        return _ratio(np.trace(self.confusion_4[:, :4]), self.n)

    @property
    def best_constant_pct(self) -> float | None:
        """Percent misclassification of the best single answer on these cells (all wall or
        all object, whichever is right more often): the strongest trivial baseline, chosen
        knowing the test cells."""
        true = self.confusion_2.sum(axis=1)
        r = _ratio(float(true.min()), self.n)
        return None if r is None else 100.0 * r

    def summary(self) -> dict[str, Any]:
        """JSON-able metrics (no per-frame rows)."""
        return {
            "n": self.n,
            "misclassification_pct": self.misclassification_pct,
            "unknown_pct": self.unknown_pct,
            "majority_baseline_pct": self.majority_baseline_pct,
            "best_constant_pct": self.best_constant_pct,
            "paper_baseline_pct": PAPER_BASELINE_PCT,
            "object_recall": self.object_recall,
            "object_precision": self.object_precision,
            "wall_recall": self.wall_recall,
            "accuracy_4": self.accuracy_4,
            "confusion_2": self.confusion_2.tolist(),
            "confusion_4": self.confusion_4.tolist(),
            "every": self.every,
        }

    def to_dict(self) -> dict[str, Any]:
        """:meth:`summary` plus the per-frame rows."""
        return {**self.summary(), "per_frame": list(self.per_frame)}

    @classmethod
    def pool(cls, evaluations: Sequence[Evaluation]) -> Evaluation:
        """One evaluation over the union of the cells of several (confusions add up)."""
        if not evaluations:
            raise ValueError("pool needs at least one evaluation")
        labels = {e.majority_label for e in evaluations}
        return cls(confusion_4=np.sum([e.confusion_4 for e in evaluations], axis=0),
                   per_frame=[r for e in evaluations for r in e.per_frame],
                   majority_label=labels.pop() if len(labels) == 1 else None,
                   every=evaluations[0].every)


def scored_frames(frames: np.ndarray, groups: np.ndarray | None = None, *, every: int = DEFAULT_EVERY) -> np.ndarray:
    """Mask of rows whose frame is scored: ``(frame - first frame of its group) % every == 0``."""
    frames = np.asarray(frames, dtype=np.int64)
    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    if groups is None:
        first = frames.min() if len(frames) else 0
        return (frames - first) % every == 0
    groups = np.asarray(groups)
    _, inv = np.unique(groups, return_inverse=True)
    first = np.full(inv.max() + 1 if len(inv) else 0, np.iinfo(np.int64).max)
    np.minimum.at(first, inv, frames)
    return (frames - first[inv]) % every == 0


def evaluate(y_true, y_pred, *, frames=None, groups=None, every: int = DEFAULT_EVERY,
             majority_label: int | None = None) -> Evaluation:
    """Score per-cell predictions against cell labels by the paper's metric.

    Parameters
    ----------
    y_true : array-like of int, shape (n_cells,)
        0 wall, 1 floor, 2 ceiling, 3 object, 255 unlabelled (not scored).
    y_pred : array-like of int, shape (n_cells,)
        Codes 0..4 (4 = unknown).
    frames : array-like of int, shape (n_cells,), optional
        Frame index of each cell; without it every row is scored and no per-frame rows exist.
    groups : array-like, shape (n_cells,), optional
        Video / set of each cell (frames are counted from each group's first frame).
    every : int, default 50
        Score every ``every``-th frame; 1 scores every frame given.
    majority_label : int, optional
        Label of the majority baseline (e.g. the training set's majority).

    Returns
    -------
    Evaluation
    """
    y_true = np.asarray(y_true).astype(np.int64).ravel()
    y_pred = np.asarray(y_pred).astype(np.int64).ravel()
    if y_true.shape != y_pred.shape:
        raise ValueError(f"y_true has {len(y_true)} cells but y_pred has {len(y_pred)}")
    bad_t = ~np.isin(y_true, (0, 1, 2, 3, UNLABELLED))
    if bad_t.any():
        raise ValueError(f"y_true holds codes {np.unique(y_true[bad_t])[:5].tolist()} outside 0..3, 255")
    keep = y_true != UNLABELLED
    bad_p = keep & ~np.isin(y_pred, (0, 1, 2, 3, UNKNOWN))
    if bad_p.any():
        raise ValueError(f"y_pred holds codes {np.unique(y_pred[bad_p])[:5].tolist()} outside 0..4")
    if frames is not None:
        frames = np.asarray(frames, dtype=np.int64).ravel()
        if frames.shape != y_true.shape:
            raise ValueError(f"frames has {len(frames)} rows but y_true has {len(y_true)}")
        keep &= scored_frames(frames, groups, every=every)
    groups_arr = None if groups is None else np.asarray(groups).ravel()
    if groups_arr is not None and groups_arr.shape != y_true.shape:
        raise ValueError(f"groups has {len(groups_arr)} rows but y_true has {len(y_true)}")
    t, p = y_true[keep], y_pred[keep]
    confusion = np.bincount(t * 5 + p, minlength=20).reshape(4, 5)

    per_frame: list[dict] = []
    if frames is not None and keep.any():
        wrong = collapse_wall_object(t) != collapse_wall_object(p)
        f = frames[keep]
        g = np.zeros(len(f), dtype=np.int64) if groups_arr is None else groups_arr[keep]
        keys, inv = np.unique(np.stack([np.unique(g, return_inverse=True)[1], f], axis=1),
                              axis=0, return_inverse=True)
        inv = inv.ravel()
        n = np.bincount(inv)
        w = np.bincount(inv, weights=wrong)
        gnames = np.unique(g)
        for (gi, fi), ni, wi in zip(keys, n, w, strict=True):
            per_frame.append({"group": None if groups_arr is None else plain(gnames[gi]),
                              "frame": int(fi), "n": int(ni), "wrong": int(wi),
                              "error_pct": 100.0 * wi / ni})
    return Evaluation(confusion_4=confusion, per_frame=per_frame, majority_label=majority_label,
                      every=every)


def plain(v: Any) -> Any:
    """A numpy scalar as the Python value (for JSON); anything else unchanged."""
    return v.item() if isinstance(v, np.generic) else v


# --------------------------------------------------------------------------------------------
# tables shaped like the paper's Table 1
# --------------------------------------------------------------------------------------------
def results_table(evaluations: Mapping[str, Mapping[str, Evaluation]], *,
                  experiments: Sequence[str] | None = None) -> dict[str, Any]:
    """Per-dataset results, one column per experiment (``FD``, ``BSS``, ``All``...).

    Parameters
    ----------
    evaluations : ``{dataset: {experiment: Evaluation}}``
    experiments : column order; default the order first seen

    Returns
    -------
    dict (JSON-able)
        ``{"experiments": [...], "rows": [{"dataset", "n", "paper_baseline_pct",
        "majority_baseline_pct", "results": {exp: Evaluation.summary()}}], "pooled": {...}}``;
        ``pooled`` is one row over all datasets (confusions summed).
    """
    if experiments is None:
        experiments = list(dict.fromkeys(e for per in evaluations.values() for e in per))
    rows = []
    for name, per in evaluations.items():
        rows.append(_row(str(name), per, experiments))
    pooled_per = {e: Evaluation.pool([per[e] for per in evaluations.values() if e in per])
                  for e in experiments
                  if any(e in per for per in evaluations.values())}
    return {"experiments": list(experiments), "rows": rows,
            "pooled": _row("pooled", pooled_per, experiments)}


def _row(name: str, per: Mapping[str, Evaluation], experiments: Sequence[str]) -> dict[str, Any]:
    first = next(iter(per.values()), None)
    return {"dataset": name, "n": None if first is None else first.n,
            "paper_baseline_pct": PAPER_BASELINE_PCT,
            "majority_baseline_pct": None if first is None else first.majority_baseline_pct,
            "results": {e: per[e].summary() for e in experiments if e in per}}


def _fmt(v: Any, pct: bool) -> str:
    if v is None:
        return "-"
    return f"{v:.1f}" if pct else f"{v:.2f}"


def table_markdown(table: Mapping[str, Any], *, metric: str = "misclassification_pct",
                   pooled: bool = True) -> str:
    """The table as markdown: ``| Dataset | Base% | Majority% | <exp>% ... |``.

    ``metric`` is any key of :meth:`Evaluation.summary` (``misclassification_pct``,
    ``object_recall``, ``unknown_pct``...); percentages print with one decimal, ratios two.
    """
    exps = table["experiments"]
    pct = metric.endswith("_pct")
    unit = "%" if pct else f" {metric}"
    lines = ["| Dataset | Base% | Majority% | " + " | ".join(f"{e}{unit}" for e in exps) + " |",
             "|---|---:|---:|" + "---:|" * len(exps)]
    pooled_row = table.get("pooled")
    rows: list[Mapping[str, Any]] = list(table["rows"])
    if pooled and pooled_row:
        rows.append(pooled_row)
    for r in rows:
        cells = [_fmt(r["results"][e][metric], pct) if e in r["results"] else "-" for e in exps]
        name = f"**{r['dataset']}**" if r is pooled_row else r["dataset"]
        lines.append(f"| {name} | {_fmt(r['paper_baseline_pct'], True)} | "
                     f"{_fmt(r['majority_baseline_pct'], True)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
