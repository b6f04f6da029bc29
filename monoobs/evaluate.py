"""Evaluation by the paper's metric (section IV), and reports a person would rather look at.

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

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from monoobs.labels import OBJECT, UNKNOWN, UNLABELLED, WALL, collapse_wall_object
from monoobs.overlay import contact_sheet

__all__ = [
    "PAPER_BASELINE_PCT",
    "Evaluation",
    "confusion_image",
    "evaluate",
    "line_plot_image",
    "results_table",
    "scored_frames",
    "table_markdown",
    "write_report",
]

PAPER_BASELINE_PCT = 50.0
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
    every: int = 50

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

    def summary(self) -> dict[str, Any]:
        """JSON-able metrics (no per-frame rows)."""
        return {
            "n": self.n,
            "misclassification_pct": self.misclassification_pct,
            "unknown_pct": self.unknown_pct,
            "majority_baseline_pct": self.majority_baseline_pct,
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


def scored_frames(frames: np.ndarray, groups: np.ndarray | None = None, *, every: int = 50) -> np.ndarray:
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


def evaluate(y_true, y_pred, *, frames=None, groups=None, every: int = 50,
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
            per_frame.append({"group": None if groups_arr is None else _plain(gnames[gi]),
                              "frame": int(fi), "n": int(ni), "wrong": int(wi),
                              "error_pct": 100.0 * wi / ni})
    return Evaluation(confusion_4=confusion, per_frame=per_frame, majority_label=majority_label,
                      every=every)


def _plain(v: Any) -> Any:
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


# --------------------------------------------------------------------------------------------
# pictures (OpenCV drawing; RGB arrays, written as PNG)
# --------------------------------------------------------------------------------------------
FONT = cv2.FONT_HERSHEY_SIMPLEX
PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
           (140, 86, 75), (227, 119, 194), (127, 127, 127)]


def _text(img, s, org, scale=0.5, colour=(20, 20, 20), thick=1):
    cv2.putText(img, str(s), (int(org[0]), int(org[1])), FONT, scale, colour, thick, cv2.LINE_AA)


def _text_width(s, scale=0.5, thick=1) -> int:
    return cv2.getTextSize(str(s), FONT, scale, thick)[0][0]


def confusion_image(confusion: np.ndarray, row_names: Sequence[str], col_names: Sequence[str], *,
                    title: str = "", cell: int = 90) -> np.ndarray:
    """A confusion matrix as an RGB picture: each cell shaded by its share of the true row,
    with the count and the row percentage written in it.

    Returns
    -------
    ndarray of uint8, shape (H, W, 3)
    """
    c = np.asarray(confusion, dtype=np.int64)
    nr, nc = c.shape
    left, top = 110, 70
    img = np.full((top + nr * cell + 40, left + nc * cell + 20, 3), 255, np.uint8)
    _text(img, title, (10, 24), 0.6, thick=1)
    _text(img, "predicted", (left + nc * cell // 2 - 35, 44), 0.45, (90, 90, 90))
    row_tot = c.sum(axis=1, keepdims=True)
    share = np.divide(c, row_tot, out=np.zeros(c.shape), where=row_tot > 0)
    for j, name in enumerate(col_names):
        _text(img, name, (left + j * cell + (cell - _text_width(name, 0.45)) // 2, top - 8), 0.45)
    for i, name in enumerate(row_names):
        _text(img, name, (left - 10 - _text_width(name, 0.45), top + i * cell + cell // 2 + 5), 0.45)
        for j in range(nc):
            x0, y0 = left + j * cell, top + i * cell
            s = share[i, j]
            base = np.array((40, 110, 200) if i == j else (210, 60, 50), float)
            colour = tuple(int(v) for v in np.rint(255 - s * (255 - base)))
            cv2.rectangle(img, (x0, y0), (x0 + cell - 1, y0 + cell - 1), colour, -1)
            cv2.rectangle(img, (x0, y0), (x0 + cell - 1, y0 + cell - 1), (200, 200, 200), 1)
            ink = (255, 255, 255) if s > 0.55 else (20, 20, 20)
            cnt, pct = str(c[i, j]), f"{100 * s:.0f}%"
            _text(img, cnt, (x0 + (cell - _text_width(cnt, 0.6, 2)) // 2, y0 + cell // 2), 0.6, ink, 2)
            _text(img, pct, (x0 + (cell - _text_width(pct, 0.45)) // 2, y0 + cell // 2 + 22), 0.45, ink)
    _text(img, "rows: true class; shade and % = share of the true row", (10, img.shape[0] - 14),
          0.4, (90, 90, 90))
    return img


def line_plot_image(series: Mapping[str, tuple[Sequence[float], Sequence[float]]], *,
                    title: str = "", xlabel: str = "", ylabel: str = "",
                    size: tuple[int, int] = (900, 320), y_range: tuple[float, float] | None = None,
                    hlines: Mapping[str, float] | None = None) -> np.ndarray:
    """Lines (with point markers) on labelled axes, as an RGB picture.

    ``series`` maps a legend name to ``(x, y)``; ``hlines`` draws dashed reference levels
    (e.g. a baseline).
    """
    w, h = size
    left, right, top, bottom = 60, 20, 52, 46
    img = np.full((h, w, 3), 255, np.uint8)
    _text(img, title, (10, 22), 0.55)
    xs = [float(v) for x, _ in series.values() for v in x]
    ys = [float(v) for _, y in series.values() for v in y] + list((hlines or {}).values())
    x0, x1 = (min(xs), max(xs)) if xs else (0.0, 1.0)
    if x1 == x0:
        x0, x1 = x0 - 1, x1 + 1
    y0, y1 = y_range if y_range is not None else (min(0.0, min(ys, default=0)), max(ys, default=1) * 1.05 or 1)
    if y1 == y0:
        y1 = y0 + 1

    def px(x, y):
        return (int(round(left + (x - x0) / (x1 - x0) * (w - left - right))),
                int(round(h - bottom - (y - y0) / (y1 - y0) * (h - top - bottom))))

    for t in np.linspace(y0, y1, 5):
        p = px(x0, t)
        cv2.line(img, (left, p[1]), (w - right, p[1]), (230, 230, 230), 1)
        _text(img, f"{t:.0f}" if abs(y1 - y0) >= 5 else f"{t:.2f}", (5, p[1] + 4), 0.4, (80, 80, 80))
    distinct = sorted(set(xs))
    for t in distinct if 1 < len(distinct) <= 12 else np.linspace(x0, x1, 6):
        p = px(t, y0)
        label = f"{t:.0f}"
        cv2.line(img, (p[0], h - bottom), (p[0], h - bottom + 4), (60, 60, 60), 1)
        _text(img, label, (p[0] - _text_width(label, 0.4) // 2, h - bottom + 18), 0.4, (80, 80, 80))
    cv2.line(img, (left, top), (left, h - bottom), (60, 60, 60), 1)
    cv2.line(img, (left, h - bottom), (w - right, h - bottom), (60, 60, 60), 1)
    _text(img, xlabel, (w // 2 - _text_width(xlabel, 0.45) // 2, h - 10), 0.45, (60, 60, 60))
    _text(img, ylabel, (5, top - 10), 0.4, (60, 60, 60))
    for name, level in (hlines or {}).items():
        a, b = px(x0, level), px(x1, level)
        for xa in range(a[0], b[0], 12):
            cv2.line(img, (xa, a[1]), (min(xa + 6, b[0]), a[1]), (150, 150, 150), 1)
        _text(img, name, (b[0] - _text_width(name, 0.4) - 2, a[1] - 4), 0.4, (120, 120, 120))
    lx = max(w // 2, 30 + _text_width(title, 0.55))
    for k, (name, (x, y)) in enumerate(series.items()):
        colour = PALETTE[k % len(PALETTE)]
        pts = np.array([px(float(a), float(b)) for a, b in zip(x, y, strict=True)], np.int32)
        if len(pts) > 1:
            cv2.polylines(img, [pts.reshape(-1, 1, 2)], False, colour, 2, cv2.LINE_AA)
        for p in pts:
            cv2.circle(img, (int(p[0]), int(p[1])), 3, colour, -1, cv2.LINE_AA)
        cv2.line(img, (lx, 17), (lx + 18, 17), colour, 3)
        _text(img, name, (lx + 22, 22), 0.42)
        lx += 40 + _text_width(name, 0.42)
    return img


def _write_png(path: Path, rgb: np.ndarray) -> Path:
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)):
        raise OSError(f"{path}: could not write PNG")
    return path


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name) or "x"


def write_report(out_dir: str | os.PathLike,
                 evaluations: Evaluation | Mapping[str, Mapping[str, Evaluation]], *,
                 overlays: Sequence[np.ndarray] | None = None,
                 captions: Sequence[str] | None = None, title: str = "monoobs evaluation",
                 sheet_cols: int = 4) -> dict[str, Path]:
    """Write ``report.md``, ``report.json`` and PNG pictures into ``out_dir``.

    Pictures: ``confusion_<exp>.png`` (2-class, with unknown, pooled over datasets) and
    ``confusion4_<exp>.png`` (4-class), ``per_frame_error.png`` (2-class error along each
    video, one panel per dataset, one line per experiment, the 50 % baseline dashed) and, when
    ``overlays`` are given (e.g. :func:`monoobs.overlay.overlay_frame` outputs),
    ``contact_sheet.png``.

    Parameters
    ----------
    out_dir : created if missing
    evaluations : one :class:`Evaluation` or ``{dataset: {experiment: Evaluation}}``
    overlays : RGB images for the contact sheet; ``captions`` one per image

    Returns
    -------
    dict name -> path of everything written
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if isinstance(evaluations, Evaluation):
        evaluations = {"all": {"model": evaluations}}
    table = results_table(evaluations)
    written: dict[str, Path] = {}
    md = [f"# {title}", "", "## Percent misclassification (paper section IV)", "",
          table_markdown(table), "Unknown predictions count as misclassified; their share:", "",
          table_markdown(table, metric="unknown_pct"), "## Object recall", "",
          table_markdown(table, metric="object_recall"), "## Object precision", "",
          table_markdown(table, metric="object_precision"), "## Pictures", ""]

    for exp in table["experiments"]:
        pooled = Evaluation.pool([per[exp] for per in evaluations.values() if exp in per])
        name = f"confusion_{_safe(exp)}"
        written[name] = _write_png(out / f"{name}.png", confusion_image(
            pooled.confusion_2, ("wall", "object"), ("wall", "object", "unknown"),
            title=f"{exp}: wall / object (n={pooled.n})"))
        name4 = f"confusion4_{_safe(exp)}"
        written[name4] = _write_png(out / f"{name4}.png", confusion_image(
            pooled.confusion_4, TRUE_NAMES_4, PRED_NAMES_4, title=f"{exp}: 4 classes", cell=80))
        md += [f"![{exp} confusion]({name}.png) ![{exp} 4-class confusion]({name4}.png)", ""]

    panels = []
    for ds, per in evaluations.items():
        series = {}
        for exp, ev in per.items():
            rows = sorted(ev.per_frame, key=lambda r: (str(r["group"]), r["frame"]))
            if rows:
                series[exp] = ([r["frame"] for r in rows], [r["error_pct"] for r in rows])
        if series:
            panels.append(line_plot_image(series, title=f"{ds}: error per scored frame",
                                          xlabel="frame", ylabel="% misclassified",
                                          y_range=(0, 100), hlines={"50% baseline": 50.0}))
    if panels:
        written["per_frame_error"] = _write_png(out / "per_frame_error.png", np.vstack(panels))
        md += ["![error per frame](per_frame_error.png)", ""]
    if overlays:
        written["contact_sheet"] = _write_png(out / "contact_sheet.png", contact_sheet(
            list(overlays), cols=sheet_cols, captions=captions))
        md += ["![overlays: white = wall, red = object, grey hatch = unknown](contact_sheet.png)", ""]

    data = {"title": title, "table": table,
            "per_frame": {ds: {e: ev.per_frame for e, ev in per.items()}
                          for ds, per in evaluations.items()}}
    written["json"] = out / "report.json"
    written["json"].write_text(json.dumps(data, indent=2, default=_plain))
    written["markdown"] = out / "report.md"
    written["markdown"].write_text("\n".join(md))
    return written
