"""Write an agreement report as CSV tables and heatmap PNGs (OpenCV only)."""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from monoobs.agreement.summary import AgreementReport
from monoobs.labels import LABEL_NAMES

FONT = cv2.FONT_HERSHEY_SIMPLEX


def _write(path: Path, header: list[str], rows: list[list[Any]]) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        w.writerows([["" if v is None else v for v in row] for row in rows])


def _ci(ci: list[float] | None) -> list[float | None]:
    return [None, None] if ci is None else list(ci)


def heatmap(matrix: np.ndarray, rows: list[str], cols: list[str], *, title: str,
            vmin: float = -1.0, vmax: float = 1.0, fmt: str = "{:.2f}",
            row_axis: str = "", col_axis: str = "") -> np.ndarray:
    """A labelled heatmap image (BGR uint8): one square per entry with its value written in
    it, NaN entries grey with "n/a", a title, axis names and a colour bar from vmin to vmax."""
    m = np.asarray(matrix, dtype=float)
    cell = 64 if max(m.shape) <= 10 else 40
    label_w = max([cv2.getTextSize(s, FONT, 0.5, 1)[0][0] for s in rows] + [20]) + 40
    label_h = max([cv2.getTextSize(s, FONT, 0.5, 1)[0][0] for s in cols] + [20]) + 20
    top = 40 + label_h
    h = top + cell * m.shape[0] + 60
    w = max(label_w + cell * m.shape[1] + 140, 420)
    img = np.full((h, w, 3), 255, dtype=np.uint8)
    cv2.putText(img, title, (10, 25), FONT, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    scaled = np.clip((np.nan_to_num(m, nan=vmin) - vmin) / max(vmax - vmin, 1e-12), 0, 1)
    colours = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)
    for i in range(m.shape[0]):
        for j in range(m.shape[1]):
            x0, y0 = label_w + j * cell, top + i * cell
            finite = np.isfinite(m[i, j])
            colour = tuple(int(c) for c in colours[i, j]) if finite else (200, 200, 200)
            cv2.rectangle(img, (x0, y0), (x0 + cell - 1, y0 + cell - 1), colour, -1)
            cv2.rectangle(img, (x0, y0), (x0 + cell - 1, y0 + cell - 1), (255, 255, 255), 1)
            text = fmt.format(m[i, j]) if finite else "n/a"
            ink = (0, 0, 0) if (not finite or scaled[i, j] > 0.55) else (255, 255, 255)
            tw = cv2.getTextSize(text, FONT, 0.42, 1)[0][0]
            cv2.putText(img, text, (x0 + (cell - tw) // 2, y0 + cell // 2 + 5), FONT, 0.42, ink,
                        1, cv2.LINE_AA)
    for i, s in enumerate(rows):
        tw = cv2.getTextSize(s, FONT, 0.5, 1)[0][0]
        cv2.putText(img, s, (label_w - tw - 8, top + i * cell + cell // 2 + 5), FONT, 0.5,
                    (0, 0, 0), 1, cv2.LINE_AA)
    # column labels written vertically: draw on a strip, rotate
    strip = np.full((cell * m.shape[1], label_h, 3), 255, dtype=np.uint8)
    for j, s in enumerate(cols):
        cv2.putText(strip, s, (4, j * cell + cell // 2 + 5), FONT, 0.5, (0, 0, 0), 1,
                    cv2.LINE_AA)
    strip = cv2.rotate(strip, cv2.ROTATE_90_COUNTERCLOCKWISE)
    img[40:40 + label_h, label_w:label_w + cell * m.shape[1]] = strip
    if row_axis or col_axis:
        cv2.putText(img, f"rows: {row_axis}; columns: {col_axis}", (10, h - 20), FONT, 0.5,
                    (60, 60, 60), 1, cv2.LINE_AA)
    # colour bar
    bx, by, bh = label_w + cell * m.shape[1] + 30, top, max(cell * m.shape[0], 120)
    bar = cv2.applyColorMap(np.linspace(255, 0, bh).astype(np.uint8)[:, None], cv2.COLORMAP_VIRIDIS)
    if by + bh > h:
        img = np.vstack([img, np.full((by + bh - h + 10, w, 3), 255, np.uint8)])
    img[by:by + bh, bx:bx + 18] = np.repeat(bar, 18, axis=1)
    for v, y in ((vmax, by + 5), (vmin, by + bh)):
        cv2.putText(img, fmt.format(v), (bx + 24, y), FONT, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def write_report(report: AgreementReport, out_dir: str | os.PathLike[str]) -> list[Path]:
    """Write the report's tables as CSV and its heatmaps as PNG into ``out_dir``.

    Files: ``summary.csv``, ``cohen_kappa.csv``, ``cohen_matrix.csv``, ``confusion.csv``,
    ``per_class.csv``, ``per_annotator.csv``, ``per_frame.csv``, ``dawid_skene.csv``,
    ``kappa_heatmap.png`` (pairwise Cohen's kappa) and ``dawid_skene_confusion.png`` (each
    annotator's estimated confusion matrix, side by side).

    Returns
    -------
    list of Path
        The files written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    d = report.to_dict()
    written: list[Path] = []

    def table(name: str, header: list[str], rows: list[list[Any]]) -> None:
        _write(out / name, header, rows)
        written.append(out / name)

    table("summary.csv", ["statistic", "value", "ci95_low", "ci95_high", "n_items",
                          "interpretation", "reason", "cells"],
          [[key, d[key]["value"], *_ci(d[key]["ci95"]), d[key]["n_items"],
            d[key].get("interpretation"), d[key]["reason"], d[key]["cells"]]
           for key in ("fleiss_kappa", "krippendorff_alpha", "percent_agreement")])
    table("cohen_kappa.csv", ["a", "b", "value", "ci95_low", "ci95_high", "n", "observed",
                              "expected", "se", "ci95_normal_low", "ci95_normal_high",
                              "interpretation", "reason"],
          [[p["a"], p["b"], p["value"], *_ci(p["ci95"]), p["n"], p["observed"], p["expected"],
            p["se"], *_ci(p["ci95_normal"]), p["interpretation"], p["reason"]]
           for p in d["cohen_kappa"]])
    names = d["annotators"]
    table("cohen_matrix.csv", ["annotator", *names],
          [[a, *row] for a, row in zip(names, d["cohen_matrix"]["values"], strict=True)])
    labels = d["labels"]
    table("confusion.csv", ["a", "b", "label_a", "label_b", "count"],
          [[p["a"], p["b"], labels[i], labels[j], p["confusion"][i][j]]
           for p in d["cohen_kappa"] for i in range(len(labels)) for j in range(len(labels))])
    table("per_class.csv", ["label", "n_ratings", "share", "fleiss_kappa", "ci95_low",
                            "ci95_high", "interpretation", "reason", "consensus_cells"],
          [[c["label"], c["n_ratings"], c["share"], c["fleiss_kappa"]["value"],
            *_ci(c["fleiss_kappa"]["ci95"]), c["fleiss_kappa"]["interpretation"],
            c["fleiss_kappa"]["reason"], c["consensus_cells"]] for c in d["per_class"]])
    table("per_annotator.csv", ["annotator", "n_ratings", "n_compared", "agreement_with_consensus",
                                "kappa_with_consensus", "kappa_reason", "dawid_skene_accuracy"],
          [[a["annotator"], a["n_ratings"], a["n_compared"], a["agreement"], a["kappa"],
            a["kappa_reason"], a["dawid_skene_accuracy"]] for a in d["per_annotator"]])
    table("per_frame.csv", ["video", "frame_index", "n_cells", "n_multi", "agreement",
                            "n_disagree"],
          [[f["video"], f["frame_index"], f["n_cells"], f["n_multi"], f["agreement"],
            f["n_disagree"]] for f in d["per_frame"]])
    ds = report.dawid_skene
    table("dawid_skene.csv", ["annotator", "true_label", "given_label", "probability"],
          [] if ds is None else
          [[a, LABEL_NAMES[ds.categories[k]], LABEL_NAMES[ds.categories[m]],
            float(ds.confusion[j, k, m])] for j, a in enumerate(ds.annotators)
           for k in range(len(ds.categories)) for m in range(len(ds.categories))])

    img = heatmap(report.kappa_matrix, names, names,
                  title=f"Cohen's kappa per pair ({report.classes} classes; n/a: undefined)",
                  row_axis="annotator a", col_axis="annotator b")
    written.append(_png(out / "kappa_heatmap.png", img))
    if ds is not None and ds.annotators:
        tiles = [heatmap(ds.confusion[j], labels, labels, title=f"{a}: P(given | true)",
                         vmin=0.0, vmax=1.0, row_axis="true label", col_axis="given label")
                 for j, a in enumerate(ds.annotators)]
        hmax = max(t.shape[0] for t in tiles)
        tiles = [np.vstack([t, np.full((hmax - t.shape[0], t.shape[1], 3), 255, np.uint8)])
                 for t in tiles]
        written.append(_png(out / "dawid_skene_confusion.png", np.hstack(tiles)))
    return written


def _png(path: Path, img: np.ndarray) -> Path:
    if not cv2.imwrite(str(path), img):
        raise OSError(f"{path}: could not write the PNG")
    return path
