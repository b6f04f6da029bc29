"""Pictures and the markdown report of an evaluation (:mod:`monoobs.evaluate` makes the figures).

``write_report`` writes ``report.md``, ``report.json`` and PNG pictures: confusion matrices,
the error along each video and a contact sheet of prediction overlays
(:func:`monoobs.overlay.contact_sheet`).  The pictures are drawn with OpenCV as RGB arrays.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np

from monoobs.evaluate import (
    PRED_NAMES_4,
    TRUE_NAMES_4,
    Evaluation,
    plain,
    results_table,
    table_markdown,
)
from monoobs.overlay import contact_sheet
from monoobs.palette import SERIES_COLOURS

__all__ = ["confusion_image", "line_plot_image", "write_report"]

# --------------------------------------------------------------------------------------------
# pictures (OpenCV drawing; RGB arrays, written as PNG)
# --------------------------------------------------------------------------------------------
FONT = cv2.FONT_HERSHEY_SIMPLEX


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
        colour = SERIES_COLOURS[k % len(SERIES_COLOURS)]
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
    written["json"].write_text(json.dumps(data, indent=2, default=plain))
    written["markdown"] = out / "report.md"
    written["markdown"].write_text("\n".join(md))
    return written
