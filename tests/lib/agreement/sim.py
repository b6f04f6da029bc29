"""Simulated annotators for the agreement tests, and reference values built independently
of monoobs.agreement (plain Python grouping of the raw rows)."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

import numpy as np

NAMES = np.array(["wall", "floor", "ceiling", "object"])


@dataclass
class Sim:
    video: np.ndarray
    frame: np.ndarray
    row: np.ndarray
    col: np.ndarray
    annotator: np.ndarray
    label: np.ndarray  # codes 0..3
    truth: dict  # (video, frame, row, col) -> true code
    confusion: np.ndarray  # (J, 4, 4) rows true class, columns given label

    def arrays(self):
        return self.video, self.frame, self.row, self.col, self.annotator, self.label

    def records(self):
        return list(zip(self.video.tolist(), self.frame.tolist(), self.row.tolist(),
                        self.col.tolist(), self.annotator.tolist(), self.label.tolist(),
                        strict=True))


def confusions(n_raters: int, rng: np.random.Generator, accuracy=(0.6, 0.95)) -> np.ndarray:
    """Random annotator confusion matrices with the given range of diagonal values."""
    out = np.empty((n_raters, 4, 4))
    for j in range(n_raters):
        for k in range(4):
            acc = rng.uniform(*accuracy)
            off = rng.dirichlet(np.ones(3)) * (1 - acc)
            out[j, k] = np.insert(off, k, acc)
    return out


def simulate(*, n_frames: int = 60, rows: int = 6, cols: int = 8, n_raters: int = 4,
             per_frame: tuple[int, int] = (2, 4), drop: float = 0.1, seed: int = 0,
             prior=(0.45, 0.2, 0.1, 0.25), videos: int = 2, accuracy=(0.6, 0.95)) -> Sim:
    """Frames of ``rows x cols`` cells; each frame is given to a random subset of 2..4
    annotators (the app's overlap), each of whom leaves a share ``drop`` of cells unrated.
    True labels come in blobs (whole rows share a class) like real frames."""
    rng = np.random.default_rng(seed)
    conf = confusions(n_raters, rng, accuracy)
    names = np.array([f"ann{j}" for j in range(n_raters)])
    out: dict[str, list] = defaultdict(list)
    truth = {}
    for f in range(n_frames):
        video = f"v{f % videos}"
        t = rng.choice(4, size=(rows, cols), p=prior)
        t[rng.random(rows) < 0.3] = rng.choice(4, p=prior)  # spatially correlated cells
        k = rng.integers(per_frame[0], per_frame[1] + 1)
        raters = rng.choice(n_raters, size=min(k, n_raters), replace=False)
        for r in range(rows):
            for c in range(cols):
                truth[(video, f, r, c)] = int(t[r, c])
        for j in raters:
            cum = conf[j, t].cumsum(axis=-1)  # (rows, cols, 4)
            given = np.minimum((rng.random((rows, cols))[..., None] > cum).sum(axis=-1), 3)
            keep = rng.random((rows, cols)) >= drop
            rr, cc = np.nonzero(keep)
            out["video"] += [video] * rr.size
            out["frame"] += [f] * rr.size
            out["row"] += rr.tolist()
            out["col"] += cc.tolist()
            out["annotator"] += [names[j]] * rr.size
            out["label"] += given[rr, cc].tolist()
    return Sim(np.array(out["video"]), np.array(out["frame"]), np.array(out["row"]),
               np.array(out["col"]), np.array(out["annotator"]), np.array(out["label"]),
               truth, conf)


def by_item(sim: Sim) -> dict:
    """(video, frame, row, col) -> {annotator: code}, by plain grouping."""
    items: dict = defaultdict(dict)
    for v, f, r, c, a, lab in sim.records():
        items[(v, f, r, c)][a] = lab
    return items
