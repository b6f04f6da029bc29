"""Inter-annotator agreement of a project's labels, consensus and gold labels (issue #10).

The database's labels become a :class:`monoobs.agreement.Ratings` table in one query (items
keyed like the ``export.csv`` rows: video id, frame index, row, col; raters by annotator name),
and the library computes everything.  One consensus rule serves the whole app
(:func:`consensus_grids`): the library's majority vote with the paper's tie rule (object wins),
a minimum number of votes, and gold labels (a reviewer's adjudication) overriding it; the masks
exports and training sets read it.  Plain functions, no FastAPI imports.

Why ~500 lines in one module: ratings, report tables, the adjudication queue, gold labels and
the consensus grids all read the same packed label query and the same gold map; they are one
service over one pair of tables (labels, gold_labels).
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import BigInteger, Text, cast, delete, func, insert, select
from sqlalchemy.orm import Session

from app.db import write_transaction
from app.errors import Invalid
from app.models import Frame, GoldHistory, GoldLabel, Label, Project, User, Video, iso_utc, utcnow
from monoobs.agreement import Coded, Ratings, agreement_report, majority_vote
from monoobs.agreement.summary import AgreementReport
from monoobs.labels import LABEL_NAMES, NAME_TO_LABEL, UNLABELLED

#: bootstrap replicates of the report's 95% CIs (over frames; seeded, so reproducible)
N_BOOT = 200
SEED = 0
#: the downloadable tables of a report (``?table=``)
TABLES = ("summary", "cohen", "matrix", "confusion", "per_class", "per_annotator", "per_frame",
          "dawid_skene")
#: label codes as exports state them
LABEL_CODES: dict[str, str] = {**{str(k): v for k, v in LABEL_NAMES.items()},
                               str(UNLABELLED): "unlabelled"}


def default_min_votes(project: Project) -> int:
    """Votes the consensus winner needs by default: 2 when the project asks for overlap (two or
    more annotators per frame), else 1 (issue #14, item 10)."""
    return 2 if (project.overlap or 1) >= 2 else 1


def check_min_votes(value: int | None, project: Project) -> int:
    if value is None:
        return default_min_votes(project)
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise Invalid(f"min_votes must be a whole number >= 1, got {value!r}")
    return value


# -- filters -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Filter:
    """Which labels a report reads: videos of the project, a frame-index range, annotators."""

    video_ids: tuple[int, ...] | None = None
    frames: tuple[int, int] | None = None
    annotators: tuple[str, ...] | None = None

    def query_string(self) -> str:
        parts = []
        if self.video_ids and len(self.video_ids) == 1:
            parts.append(f"video={self.video_ids[0]}")
        if self.frames is not None:
            parts.append(f"frames={self.frames[0]}-{self.frames[1]}")
        if self.annotators:
            parts.append("annotators=" + ",".join(self.annotators))
        return "&".join(parts)


def parse_frames(value: str | None) -> tuple[int, int] | None:
    """``"A-B"`` (inclusive frame indices, ``A <= B``), ``"A"`` (one frame) or empty."""
    if value is None or not value.strip():
        return None
    lo, sep, hi = value.strip().partition("-")
    try:
        a = int(lo)
        b = int(hi) if sep else a
    except ValueError:
        raise Invalid(f"frames must be A-B (frame indices, e.g. 0-500), got {value[:40]!r}") from None
    if a < 0 or b < a:
        raise Invalid(f"frames must be A-B with 0 <= A <= B, got {value[:40]!r}")
    return a, b


def parse_annotators(session: Session, project: Project, value: str | None) -> tuple[str, ...] | None:
    """``"a,b"``: names of users with labels in the project (unknown names are a 422)."""
    if value is None or not value.strip():
        return None
    names = tuple(dict.fromkeys(n.strip() for n in value.split(",") if n.strip()))
    if not names:
        return None
    known = set(session.scalars(
        select(User.name).where(User.name.in_(names))))
    missing = [n for n in names if n not in known]
    if missing:
        raise Invalid(f"annotators: no user named {', '.join(repr(n) for n in missing)}")
    return names


def make_filter(session: Session, project: Project, *, video: int | None = None,
                frames: str | None = None, annotators: str | None = None) -> Filter:
    """Validate the query parameters of a report against the project."""
    vids = None
    if video is not None:
        v = session.get(Video, video)
        if v is None or v.project_id != project.id:
            raise Invalid(f"video {video} is not in project {project.name!r}")
        vids = (video,)
    return Filter(video_ids=vids, frames=parse_frames(frames),
                  annotators=parse_annotators(session, project, annotators))


# -- ratings ----------------------------------------------------------------------------------
#: a label row packed into two integers in SQL: (frame id, row, col) and (annotator id, label)
_ROW_BITS = 12
_FRAME_SHIFT = 2 * _ROW_BITS


def _label_conditions(project: Project, flt: Filter) -> list:
    cond = [Video.project_id == project.id]
    if flt.video_ids is not None:
        cond.append(Video.id.in_(flt.video_ids))
    if flt.frames is not None:
        cond += [Frame.index >= flt.frames[0], Frame.index <= flt.frames[1]]
    if flt.annotators is not None:
        cond.append(Label.annotator_id.in_(select(User.id).where(User.name.in_(flt.annotators))))
    return cond


def label_arrays(session: Session, conditions: list) -> tuple[np.ndarray, ...]:
    """``(frame_id, row, col, annotator_id, label)`` int64 columns of the labels matching
    ``conditions`` (over Label, Frame, Video), in one query returning one row.

    The database packs each label into ``"key,who"`` (``key = frame_id * 2^24 + row * 2^12 +
    col``, ``who = annotator_id * 4 + label``) and concatenates them, so 240,000 labels cross
    the driver as one string that numpy parses, instead of 240,000 row objects.
    """
    key = (cast(Label.frame_id, BigInteger) * (1 << _FRAME_SHIFT)
           + cast(Label.row, BigInteger) * (1 << _ROW_BITS) + Label.col)
    who = cast(Label.annotator_id, BigInteger) * 4 + Label.label
    item = cast(key, Text).concat(",").concat(cast(who, Text))
    agg = (func.string_agg(item, ",") if session.get_bind().dialect.name == "postgresql"
           else func.group_concat(item, ","))
    q = (select(agg).select_from(Label).join(Frame, Frame.id == Label.frame_id)
         .join(Video, Video.id == Frame.video_id).where(*conditions))
    text = session.scalar(q)
    packed = (np.fromstring(text, dtype=np.int64, sep=",") if text
              else np.zeros(0, np.int64)).reshape(-1, 2)
    packed = packed[np.lexsort((packed[:, 1], packed[:, 0]))]  # by frame, cell, annotator
    k, w = packed[:, 0], packed[:, 1]
    mask = (1 << _ROW_BITS) - 1
    return (k >> _FRAME_SHIFT, (k >> _ROW_BITS) & mask, k & mask, w >> 2, w & 3)


def ratings(session: Session, project: Project, flt: Filter | None = None) -> Ratings:
    """The project's labels (filtered) as a :class:`~monoobs.agreement.Ratings` table.

    One query for the labels (:func:`label_arrays`), two small ones for the frames and the
    annotator names; the rest is numpy.  Items are keyed like the ``export.csv`` rows
    (``video`` is the video id as text, raters by name), so a report on the exported CSV gives
    the same figures.
    """
    flt = flt or Filter()
    fid, row, col, aid, lab = label_arrays(session, _label_conditions(project, flt))
    if fid.size == 0:
        return Ratings.from_arrays([], [], [], [], [], [])
    frames = np.asarray(session.execute(
        select(Frame.id, Frame.video_id, Frame.index).join(Video, Video.id == Frame.video_id)
        .where(Video.project_id == project.id).order_by(Frame.id)).all(), dtype=np.int64)
    pos = np.searchsorted(frames[:, 0], fid)
    ids = np.unique(aid)
    names = dict(session.execute(select(User.id, User.name).where(User.id.in_(ids.tolist()))).all())
    who = np.asarray([names[int(i)] for i in ids], dtype=str)[np.searchsorted(ids, aid)]
    return Ratings.from_arrays(frames[pos, 1].astype(str), frames[pos, 2], row, col, who, lab)


def gold_map(session: Session, project: Project, flt: Filter | None = None
             ) -> dict[tuple[str, int, int, int], int]:
    """Gold labels as the library takes them: ``(video, frame_index, row, col) -> code``."""
    flt = flt or Filter()
    q = (select(Video.id, Frame.index, GoldLabel.row, GoldLabel.col, GoldLabel.label)
         .join(Frame, Frame.id == GoldLabel.frame_id).join(Video, Video.id == Frame.video_id)
         .where(Video.project_id == project.id))
    if flt.video_ids is not None:
        q = q.where(Video.id.in_(flt.video_ids))
    if flt.frames is not None:
        q = q.where(Frame.index >= flt.frames[0], Frame.index <= flt.frames[1])
    return {(str(v), int(i), int(r), int(c)): int(lab) for v, i, r, c, lab in session.execute(q)}


def report(session: Session, project: Project, flt: Filter | None = None, *, classes: int = 4,
           min_votes: int | None = None, n_boot: int = N_BOOT,
           with_gold: bool = True) -> AgreementReport:
    """The library's :func:`~monoobs.agreement.agreement_report` on the project's labels:
    bootstrap seeded (:data:`SEED`), gold labels overriding both consensus methods."""
    if classes not in (2, 4):
        raise Invalid(f"classes must be 4 or 2, got {classes!r}")
    flt = flt or Filter()
    gold = gold_map(session, project, flt) if with_gold else None
    return agreement_report(ratings(session, project, flt), classes=classes, n_boot=n_boot,
                            seed=SEED, min_votes=check_min_votes(min_votes, project),
                            gold=gold or None)


def frame_ids(session: Session, project: Project) -> dict[tuple[str, int], int]:
    """``(video id as text, frame index) -> frame id`` of the project's frames."""
    q = (select(Frame.video_id, Frame.index, Frame.id).join(Video, Video.id == Frame.video_id)
         .where(Video.project_id == project.id))
    return {(str(v), int(i)): int(f) for v, i, f in session.execute(q)}


def report_dict(session: Session, project: Project, rep: AgreementReport, flt: Filter) -> dict:
    """The report's JSON (the library's ``to_dict``, per-frame rows with their frame ids), with
    the filter and a plain statement when there is too little overlap to measure anything."""
    d = rep.to_dict()
    ids = frame_ids(session, project)
    for row in d["per_frame"]:
        row["frame_id"] = ids.get((row["video"], row["frame_index"]))
    n_multi = sum(int(n) for m, n in d["raters_per_item"].items() if int(m) >= 2)
    d["project"] = {"id": project.id, "name": project.name, "overlap": project.overlap}
    d["filter"] = {"video": list(flt.video_ids) if flt.video_ids else None,
                   "frames": list(flt.frames) if flt.frames else None,
                   "annotators": list(flt.annotators) if flt.annotators else None}
    d["n_multi_rated"] = n_multi
    d["overlap_note"] = overlap_note(project, len(d["annotators"]), n_multi)
    return d


def overlap_note(project: Project, n_annotators: int, n_multi: int) -> str | None:
    """Why nothing can be measured, and how to get overlap; ``None`` when there is some."""
    how = (f"Agreement needs cells labelled by two or more annotators. Set the project's "
           f"overlap (now {project.overlap}) to 2 or more on the admin project page "
           f"(/admin/projects/{project.id}) so each frame is assigned to that many annotators.")
    if n_annotators < 2:
        return ("Too little overlap to measure anything: "
                f"{'no annotator has' if n_annotators == 0 else 'only one annotator has'} "
                f"labelled these frames. " + how)
    if n_multi == 0:
        return "Too little overlap to measure anything: no cell was labelled by two annotators. " + how
    return None


# -- tables (CSV / JSON downloads) ---------------------------------------------------------------
def _ci(ci: list[float] | None) -> list[float | None]:
    return [None, None] if ci is None else list(ci)


def table(d: dict, name: str) -> tuple[list[str], list[list[Any]]]:
    """One table of a report dict (``summary``, ``cohen``, ``matrix``, ``confusion``,
    ``per_class``, ``per_annotator``, ``per_frame``, ``dawid_skene``): ``(header, rows)``."""
    labels = d["labels"]
    if name == "summary":
        return (["statistic", "value", "ci95_low", "ci95_high", "n_items", "interpretation",
                 "reason", "cells"],
                [[k, d[k]["value"], *_ci(d[k]["ci95"]), d[k]["n_items"],
                  d[k].get("interpretation"), d[k]["reason"], d[k]["cells"]]
                 for k in ("fleiss_kappa", "krippendorff_alpha", "percent_agreement")])
    if name == "cohen":
        return (["a", "b", "value", "ci95_low", "ci95_high", "n", "observed", "expected", "se",
                 "interpretation", "reason"],
                [[p["a"], p["b"], p["value"], *_ci(p["ci95"]), p["n"], p["observed"],
                  p["expected"], p["se"], p["interpretation"], p["reason"]]
                 for p in d["cohen_kappa"]])
    if name == "matrix":
        names = d["annotators"]
        return (["annotator", *names],
                [[a, *row] for a, row in zip(names, d["cohen_matrix"]["values"], strict=True)])
    if name == "confusion":
        return (["a", "b", "label_a", "label_b", "count"],
                [[p["a"], p["b"], labels[i], labels[j], p["confusion"][i][j]]
                 for p in d["cohen_kappa"] for i in range(len(labels))
                 for j in range(len(labels))])
    if name == "per_class":
        return (["label", "n_ratings", "share", "fleiss_kappa", "ci95_low", "ci95_high",
                 "interpretation", "reason", "consensus_cells"],
                [[c["label"], c["n_ratings"], c["share"], c["fleiss_kappa"]["value"],
                  *_ci(c["fleiss_kappa"]["ci95"]), c["fleiss_kappa"]["interpretation"],
                  c["fleiss_kappa"]["reason"], c["consensus_cells"]] for c in d["per_class"]])
    if name == "per_annotator":
        return (["annotator", "n_ratings", "n_compared", "agreement_with_consensus",
                 "kappa_with_consensus", "kappa_reason", "dawid_skene_accuracy"],
                [[a["annotator"], a["n_ratings"], a["n_compared"], a["agreement"], a["kappa"],
                  a["kappa_reason"], a["dawid_skene_accuracy"]] for a in d["per_annotator"]])
    if name == "per_frame":
        return (["video", "frame_index", "frame_id", "n_cells", "n_multi", "agreement",
                 "n_disagree"],
                [[f["video"], f["frame_index"], f.get("frame_id"), f["n_cells"], f["n_multi"],
                  f["agreement"], f["n_disagree"]] for f in d["per_frame"]])
    if name == "dawid_skene":
        ds = d["consensus"]["dawid_skene"]
        rows: list[list[Any]] = []
        if ds is not None:
            for a in ds["annotators"]:
                for k, true in enumerate(ds["labels"]):
                    for m, given in enumerate(ds["labels"]):
                        rows.append([a["annotator"], true, given, a["confusion"][k][m]])
        return ["annotator", "true_label", "given_label", "probability"], rows
    raise Invalid(f"table must be one of {', '.join(TABLES)}, got {name!r}")


def table_csv(d: dict, name: str) -> str:
    header, rows = table(d, name)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows([["" if v is None else v for v in row] for row in rows])
    return buf.getvalue()


def table_json(d: dict, name: str) -> str:
    header, rows = table(d, name)
    return json.dumps([dict(zip(header, row, strict=True)) for row in rows])


# -- adjudication ------------------------------------------------------------------------------
def queue(d: dict, *, limit: int = 200) -> list[dict]:
    """Frames with cells rated by two or more annotators, most disagreement first (disagreeing
    cells, then lower mean agreement)."""
    rows = [f for f in d["per_frame"] if f["n_multi"] > 0]
    rows.sort(key=lambda f: (-f["n_disagree"], f["agreement"] if f["agreement"] is not None else 1.0,
                             f["video"], f["frame_index"]))
    return [{**f, "adjudicate_url": f"/frames/{f['frame_id']}/adjudicate"} for f in rows[:limit]]


def frame_adjudication(session: Session, project: Project, frame: Frame, *,
                       classes: int = 4, min_votes: int | None = None) -> dict:
    """Every cell of ``frame`` with each annotator's label, the votes, the majority label, the
    Dawid-Skene label and posterior and the gold label.  Dawid-Skene is estimated on the whole
    video (one frame is too few cells to learn each annotator's confusion matrix)."""
    flt = Filter(video_ids=(frame.video_id,))
    rep = report(session, project, flt, classes=classes, min_votes=min_votes, n_boot=0)
    rows = {(c["row"], c["col"]): c for c in rep.cell_rows(str(frame.video_id), frame.index)}
    gold = {(g["row"], g["col"]): g for g in gold_cells(session, frame)}
    cells = []
    for r in range(frame.rows):
        for c in range(frame.cols):
            row = rows.get((r, c))
            g = gold.get((r, c))
            cells.append({
                "row": r, "col": c,
                "labels": row["labels"] if row else {},
                "votes": row["votes"] if row else {},
                "n_raters": row["n_raters"] if row else 0,
                "agreement": row["agreement"] if row else None,
                "consensus": None if row is None else row["majority"],
                "tie": bool(row and row["tie"]),
                "dawid_skene": row["dawid_skene"] if row else None,
                "posterior": row["posterior"] if row else None,
                "gold": g["label"] if g else None,
            })
    ds = rep.dawid_skene
    return {"frame_id": frame.id, "video_id": frame.video_id, "frame_index": frame.index,
            "rows": frame.rows, "cols": frame.cols, "width": frame.width, "height": frame.height,
            "cell_size": project.cell_size, "classes": rep.classes,
            "labels": [LABEL_NAMES[k] for k in rep.categories],
            "annotators": sorted({a for row in rows.values() for a in row["labels"]}),
            "min_votes": rep.consensus.min_votes,
            "dawid_skene_accuracy": None if ds is None else
            {a: float(acc) for a, acc in zip(ds.annotators, ds.accuracy, strict=True)},
            "image_url": f"/api/frames/{frame.id}/image", "cells": cells}


# -- gold labels -------------------------------------------------------------------------------
def gold_cells(session: Session, frame: Frame) -> list[dict]:
    q = (select(GoldLabel.row, GoldLabel.col, GoldLabel.label, User.name, GoldLabel.decided_at)
         .join(User, User.id == GoldLabel.decided_by_id).where(GoldLabel.frame_id == frame.id)
         .order_by(GoldLabel.row, GoldLabel.col))
    return [{"row": r, "col": c, "label": LABEL_NAMES[lab], "decided_by": who,
             "decided_at": iso_utc(t)} for r, c, lab, who, t in session.execute(q)]


def gold_history(session: Session, frame: Frame) -> list[dict]:
    q = (select(GoldHistory.row, GoldHistory.col, GoldHistory.old_label, GoldHistory.new_label,
                User.name, GoldHistory.changed_at)
         .join(User, User.id == GoldHistory.changed_by_id).where(GoldHistory.frame_id == frame.id)
         .order_by(GoldHistory.id))
    return [{"row": r, "col": c, "old": None if o is None else LABEL_NAMES[o],
             "new": None if n is None else LABEL_NAMES[n], "changed_by": who,
             "changed_at": iso_utc(t)} for r, c, o, n, who, t in session.execute(q)]


def put_gold(session: Session, project: Project, frame: Frame, user: User,
             cells: Iterable[tuple[int, int, str | None]]) -> int:
    """Set (or clear, ``None``) gold labels of ``frame``'s cells; all or nothing.  Every change
    is kept in ``gold_history`` (who, when, old -> new).  Returns the number of cells changed."""
    edits: dict[tuple[int, int], int | None] = {}
    for i, (r, c, lab) in enumerate(cells):
        if not (0 <= r < frame.rows and 0 <= c < frame.cols):
            raise Invalid(f"cells[{i}]: cell ({r}, {c}) is outside the {frame.rows}x{frame.cols} grid")
        if lab is not None and lab not in project.label_set:
            raise Invalid(f"cells[{i}]: label {lab!r} is not in the project's label set "
                          f"{project.label_set}")
        edits[(r, c)] = None if lab is None else NAME_TO_LABEL[lab]
    now = utcnow()
    with write_transaction(session):
        old = {(r, c): (gid, lab) for gid, r, c, lab in session.execute(
            select(GoldLabel.id, GoldLabel.row, GoldLabel.col, GoldLabel.label)
            .where(GoldLabel.frame_id == frame.id))}
        history = []
        for (r, c), new in edits.items():
            gid, before = old.get((r, c), (None, None))
            if before == new:
                continue
            history.append({"frame_id": frame.id, "row": r, "col": c, "old_label": before,
                            "new_label": new, "changed_by_id": user.id, "changed_at": now})
            if new is None:
                session.execute(delete(GoldLabel).where(GoldLabel.id == gid))
            elif gid is None:
                session.add(GoldLabel(frame_id=frame.id, row=r, col=c, label=new,
                                      decided_by_id=user.id, decided_at=now))
            else:
                row = session.get(GoldLabel, gid)
                assert row is not None
                row.label, row.decided_by_id, row.decided_at = new, user.id, now
        if history:
            session.execute(insert(GoldHistory), history)
    return len(history)


# -- the one consensus rule --------------------------------------------------------------------
def gold_grids(session: Session, video_ids: list[int]) -> dict[int, list[tuple[int, int, int]]]:
    """``{frame id: [(row, col, code), ...]}`` of the gold labels of ``video_ids``' frames."""
    out: dict[int, list[tuple[int, int, int]]] = {}
    if not video_ids:
        return out
    q = (select(GoldLabel.frame_id, GoldLabel.row, GoldLabel.col, GoldLabel.label)
         .join(Frame, Frame.id == GoldLabel.frame_id).where(Frame.video_id.in_(video_ids)))
    for fid, r, c, lab in session.execute(q):
        out.setdefault(int(fid), []).append((int(r), int(c), int(lab)))
    return out


def consensus_grids(session: Session, project: Project, video_ids: list[int] | None, *,
                    min_votes: int, use_gold: bool = True,
                    use_votes: bool = True) -> dict[int, np.ndarray]:
    """The app's one consensus: ``{frame id: (rows, cols) uint8 codes}``, 255 = unlabelled.

    Per cell, the majority vote of the annotators' labels
    (:func:`monoobs.agreement.majority_vote`, 4 classes): the winner needs ``min_votes``
    votes; tied top counts go to object (the paper's rule: "any portion of an object took
    preference over walls"), other ties to the lower code.  Gold labels (``use_gold``)
    override the vote, also on cells nobody labelled.  ``use_votes=False`` gives the gold
    labels alone.  Frames with no decided cell are left out.

    Parameters
    ----------
    video_ids : list of int or None
        Videos of ``project`` (``None``: all of them).
    min_votes : int
        Votes the winner needs (>= 1); see :func:`default_min_votes`.
    """
    if min_votes < 1:
        raise Invalid(f"min_votes must be >= 1, got {min_votes}")
    if video_ids is None:
        video_ids = list(session.scalars(select(Video.id).where(Video.project_id == project.id)))
    video_ids = [int(v) for v in video_ids]
    if not video_ids:
        return {}
    shapes = {int(f): (int(r), int(c)) for f, r, c in session.execute(
        select(Frame.id, Frame.rows, Frame.cols).where(Frame.video_id.in_(video_ids)))}
    grids: dict[int, np.ndarray] = {}
    if use_votes:
        fid, r, c, who, lab = label_arrays(session, [Video.project_id == project.id,
                                                     Frame.video_id.in_(video_ids)])
        if fid.size:
            rat = Ratings.from_arrays(fid, np.zeros_like(fid), r, c, who, lab)
            cons = majority_vote(Coded.of(rat, 4), min_votes=min_votes)
            item_f = rat.item_video.astype(np.int64)
            order = np.argsort(item_f, kind="stable")
            bounds = np.flatnonzero(np.diff(item_f[order])) + 1
            for part in np.split(order, bounds):
                f = int(item_f[part[0]])
                if f not in shapes:
                    continue
                g = np.full(shapes[f], UNLABELLED, dtype=np.uint8)
                g[rat.item_row[part], rat.item_col[part]] = cons.label[part].astype(np.uint8)
                grids[f] = g
    if use_gold:
        for f, cells in gold_grids(session, video_ids).items():
            if f not in shapes:
                continue
            if f not in grids:
                grids[f] = np.full(shapes[f], UNLABELLED, dtype=np.uint8)
            for r_, c_, lab_ in cells:
                grids[f][r_, c_] = lab_
    return {f: g for f, g in sorted(grids.items()) if (g != UNLABELLED).any()}
