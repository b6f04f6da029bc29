"""Export labels as CSV / JSON rows and as PNG masks in the labelled-set layout; import sets."""

from __future__ import annotations

import csv
import io
import json
import re
import shutil
import uuid
import zipfile
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.agreement import service as agree_svc
from app.config import Settings
from app.db import write_transaction
from app.errors import Invalid, NotFound, PayloadTooLarge
from app.frames import service as frame_svc
from app.labels import service as label_svc
from app.models import Frame, Label, Project, User, Video, iso_utc
from app.policy import Role
from app.projects import service as project_svc
from app.users import service as user_svc
from app.videos import service as video_svc
from monoobs.grid import mask_to_cell_labels
from monoobs.labels import LABEL_NAMES, UNLABELLED
from monoobs.video import IMAGE_SUFFIXES, VideoError, list_images, read_image

#: ``video`` is the video's id, ``video_name`` its uploaded file name (display text: two
#: videos may share a name, the id tells them apart); ``time`` is UTC ISO 8601 with ``Z``;
#: ``source`` (last): how the label came about, ``annotator``, ``review`` or ``prelabel``
CSV_COLUMNS = ["project", "video", "video_name", "frame_index", "row", "col", "annotator",
               "label", "time", "source"]


def label_rows(session: Session, project: Project, annotator: User | None = None) -> list[dict]:
    """Every stored label of the project (optionally one annotator's), in a stable order.

    Parameters
    ----------
    session : Session
        Any session.
    project : Project
        Whose labels.
    annotator : User, optional
        Only this annotator's labels.

    Returns
    -------
    list of dict
        One dict per label with the keys of :data:`CSV_COLUMNS`.
    """
    q = (select(Video.id, Video.original_name, Frame.index, Label.row, Label.col, User.name,
                Label.label, Label.updated_at, Label.source)
         .join(Frame, Frame.id == Label.frame_id).join(Video, Video.id == Frame.video_id)
         .join(User, User.id == Label.annotator_id).where(Video.project_id == project.id)
         .order_by(Video.id, Frame.index, User.name, Label.row, Label.col))
    if annotator is not None:
        q = q.where(Label.annotator_id == annotator.id)
    return [{"project": project.name, "video": v, "video_name": name, "frame_index": i,
             "row": r, "col": c, "annotator": a, "label": LABEL_NAMES[lab], "time": iso_utc(t),
             "source": src}
            for v, name, i, r, c, a, lab, t, src in session.execute(q)]


def to_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def to_json(project: Project, rows: list[dict]) -> str:
    return json.dumps({"project": project.name, "label_set": project.label_set,
                       "cell_size": project.cell_size, "labels": rows})


def cell_grids(session: Session, project: Project, *, annotator: User | None,
               consensus: bool = False, min_votes: int | None = None
               ) -> Iterator[tuple[Frame, np.ndarray]]:
    """``(frame, (rows, cols) uint8 codes)`` for each frame with labels: one annotator's, or the
    app's consensus (:func:`app.agreement.service.consensus_grids`: majority vote with at least
    ``min_votes`` votes, default by the project's overlap, object winning ties, gold labels
    overriding)."""
    if consensus:
        need = agree_svc.check_min_votes(min_votes, project)
        for fid, grid in agree_svc.consensus_grids(session, project, None, min_votes=need).items():
            frame = session.get(Frame, fid)
            if frame is not None:  # deleted meanwhile
                yield frame, grid
        return
    if annotator is None:
        raise Invalid("name an annotator or ask for the consensus")
    q = (select(Label.frame_id, Label.row, Label.col, Label.label)
         .join(Frame, Frame.id == Label.frame_id).join(Video, Video.id == Frame.video_id)
         .where(Video.project_id == project.id, Label.annotator_id == annotator.id))
    cells: dict[int, list[tuple[int, int, int]]] = defaultdict(list)
    for fid, r, c, lab in session.execute(q):
        cells[fid].append((r, c, lab))
    for fid in sorted(cells):
        frame = session.get(Frame, fid)
        if frame is None:  # deleted meanwhile
            continue
        grid = np.full((frame.rows, frame.cols), UNLABELLED, dtype=np.uint8)
        for r, c, lab in cells[fid]:
            grid[r, c] = lab
        yield frame, grid


def grid_to_mask(frame: Frame, grid: np.ndarray, cell_size: int) -> np.ndarray:
    """A pixel mask of the frame's size: each cell painted with its code, the rest 255."""
    mask = np.full((frame.height, frame.width), UNLABELLED, dtype=np.uint8)
    block = np.kron(grid, np.ones((cell_size, cell_size), dtype=np.uint8))
    mask[: block.shape[0], : block.shape[1]] = block
    return mask


def mask_files(session: Session, settings: Settings, project: Project, *,
               annotator: User | None, consensus: bool = False,
               min_votes: int | None = None) -> Iterator[tuple[str, bytes]]:
    """``(relative path, PNG bytes)`` of ``images/STEM.png`` and ``masks/STEM.png`` pairs, and
    ``prev/STEM.png`` (the frame before, for optical flow) for frames that have one stored."""
    for frame, grid in cell_grids(session, project, annotator=annotator, consensus=consensus,
                                  min_votes=min_votes):
        stem = f"v{frame.video_id:04d}_{frame.stem}"
        ok_m, mask_png = cv2.imencode(".png", grid_to_mask(frame, grid, project.cell_size))
        if not ok_m:  # pragma: no cover - encoder failure
            raise OSError(f"could not encode frame {frame.id}")
        yield f"images/{stem}.png", _png(frame_svc.frame_file(settings, frame), frame)
        yield f"masks/{stem}.png", mask_png.tobytes()
        prev = frame_svc.prev_file(settings, frame)
        if prev is not None:
            yield f"prev/{stem}.png", _png(prev, frame)


def _png(path: Path, frame: Frame) -> bytes:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise NotFound(f"image of frame {frame.id} cannot be read")
    ok, data = cv2.imencode(".png", image)
    if not ok:  # pragma: no cover - encoder failure
        raise OSError(f"could not encode frame {frame.id}")
    return data.tobytes()


def masks_zip(session: Session, settings: Settings, project: Project, *,
              annotator: User | None, consensus: bool = False,
              min_votes: int | None = None) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        meta: dict = {"project": project.name, "cell_size": project.cell_size,
                      "annotator": annotator.name if annotator is not None and not consensus
                      else None,
                      "consensus": consensus, "label_codes": agree_svc.LABEL_CODES}
        if consensus:
            meta["min_votes"] = agree_svc.check_min_votes(min_votes, project)
            meta["consensus_rule"] = ("majority vote of the annotators; the winner needs "
                                      "min_votes votes; ties: object, then the lower code; "
                                      "gold labels (adjudication) override")
        zf.writestr("manifest.json", json.dumps(meta))
        for rel, data in mask_files(session, settings, project, annotator=annotator,
                                    consensus=consensus, min_votes=min_votes):
            zf.writestr(rel, data)
    return buf.getvalue()


def write_mask_set(session: Session, settings: Settings, project: Project, out_dir: Path, *,
                   annotator: User | None, consensus: bool = False,
                   min_votes: int | None = None) -> int:
    """Write a labelled set into ``out_dir`` (for ``monoobs train``); returns frames written.
    A consensus set also gets ``manifest.json`` (min_votes, the label codes)."""
    n = 0
    if consensus:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "manifest.json").write_text(json.dumps({
            "project": project.name, "cell_size": project.cell_size, "consensus": True,
            "min_votes": agree_svc.check_min_votes(min_votes, project),
            "label_codes": agree_svc.LABEL_CODES}))
    for rel, data in mask_files(session, settings, project, annotator=annotator,
                                consensus=consensus, min_votes=min_votes):
        path = out_dir / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        n += rel.startswith("masks/")
    return n


def import_labelled_set(session: Session, settings: Settings, project: Project, set_dir: Path, *,
                        annotator_name: str, changed_by: User | None = None,
                        display_name: str | None = None) -> Video:
    """Import ``SET/images`` as one image-set video and ``SET/masks`` as one annotator's labels.

    Every image and mask is read and checked first (readable, values, mask size against its
    image), so a bad set stores nothing; messages name the set ``display_name`` (the uploaded
    zip's name; ``set_dir``'s name by default) and files by their place in it
    (``images/a.png``), never a server path.  The frames are extracted, then the video, its
    frames, the annotator (created without a password if missing: a label source, never
    assigned frames), the membership and the labels go in one transaction; any failure rolls
    it back and removes the extracted frames.  Cell labels come from the masks by the paper's
    rule (:func:`monoobs.grid.mask_to_cell_labels`); images without a mask are imported
    unlabelled.  ``SET/prev/STEM.*`` (optional: the frame before ``STEM`` in its video) is
    checked the same way and kept beside the frame, so mask exports give it back.
    """
    display = display_name or set_dir.name
    images_dir, masks_dir, prev_dir = set_dir / "images", set_dir / "masks", set_dir / "prev"
    if not images_dir.is_dir():
        raise Invalid(f"{display}: not a labelled set (no images/ folder)")
    images = list_images(images_dir)
    if not images:
        raise Invalid(f"{display}: images/ holds no images")
    user_svc.check_name(annotator_name, "annotator name")
    grids: dict[str, np.ndarray] = {}
    prev_files = {p.stem: p for p in list_images(prev_dir)} if prev_dir.is_dir() else {}
    prevs: dict[int, Path] = {}
    prev_names: dict[int, str] = {}
    for img in images:  # every header before any image is decoded (image bombs)
        video_svc.check_image_header(settings, img, f"{display}: images/{img.name}")
        for extra, rel in ((prev_files.get(img.stem), "prev"),
                           (masks_dir / f"{img.stem}.png", "masks")):
            if extra is not None and extra.is_file():
                video_svc.check_image_header(settings, extra, f"{display}: {rel}/{extra.name}")
    for i, img in enumerate(images):
        try:
            shape = read_image(img).shape[:2]
        except VideoError as exc:
            raise Invalid(f"{display}: {video_svc.public_message(str(exc), img, f'images/{img.name}')}") from None
        prev_path = prev_files.get(img.stem)
        if prev_path is not None:
            prel = f"prev/{prev_path.name}"
            try:
                pshape = read_image(prev_path).shape[:2]
            except VideoError as exc:
                raise Invalid(f"{display}: {video_svc.public_message(str(exc), prev_path, prel)}") from None
            if pshape != shape:
                raise Invalid(f"{display}: {prel}: frame before is {pshape[1]}x{pshape[0]}, "
                              f"image {shape[1]}x{shape[0]}")
            prevs[i], prev_names[i] = prev_path, prel
        mask_path = masks_dir / f"{img.stem}.png"
        if not mask_path.is_file():
            continue
        rel = f"masks/{mask_path.name}"
        try:
            mask = read_image(mask_path)
            if mask.shape != shape:
                raise ValueError(f"mask is {mask.shape[1]}x{mask.shape[0]}, image "
                                 f"{shape[1]}x{shape[0]}")
            grids[img.stem] = mask_to_cell_labels(mask, cell_size=project.cell_size)
        except VideoError as exc:
            raise Invalid(f"{display}: {video_svc.public_message(str(exc), mask_path, rel)}") from None
        except ValueError as exc:
            raise Invalid(f"{display}: {rel}: {exc}") from None
    ex = video_svc.extract_folder(settings, project, images_dir, error_name=f"{display}: images",
                                  every=1, stems=[p.stem for p in images], prevs=prevs,
                                  prev_names=prev_names)
    try:
        with write_transaction(session):
            video = video_svc.save_extracted(session, project, ex, original_name=display,
                                             kind="set", every=1)
            annotator = user_svc.ensure_user(session, annotator_name, Role.ANNOTATOR)
            project_svc.add_member(session, project, annotator)
            for frame in video_svc.video_frames(session, video):
                if frame.stem in grids:
                    label_svc.set_grid(session, frame, annotator, grids[frame.stem],
                                       changed_by=changed_by or annotator)
    except BaseException:
        shutil.rmtree(ex.folder, ignore_errors=True)
        raise
    return video


def unzip_labelled_set(settings: Settings, archive: Path, display: str) -> Path:
    """Extract ``images/*``, ``masks/*.png`` and ``prev/*`` (the frame before each image, if
    the set has them) of a zipped labelled set (at any depth) into a temp folder under
    generated-safe names; the caller removes it."""

    try:
        zf = zipfile.ZipFile(archive)
    except (zipfile.BadZipFile, OSError):
        raise Invalid(f"{display}: not a readable zip archive") from None
    root = settings.tmp_dir / f"set-{uuid.uuid4().hex}"
    (root / "images").mkdir(parents=True)
    (root / "masks").mkdir()
    (root / "prev").mkdir()
    total = 0
    try:
        with zf:
            for m in zf.infolist():
                parts = Path(m.filename.replace("\\", "/")).parts
                if m.is_dir() or len(parts) < 2 or parts[-2] not in ("images", "masks", "prev"):
                    continue
                name = Path(parts[-1])
                suffix = name.suffix.lower()
                if suffix not in IMAGE_SUFFIXES or (parts[-2] == "masks" and suffix != ".png"):
                    continue
                stem = re.sub(r"[^A-Za-z0-9_.-]", "_", name.stem)[:100].lstrip(".")
                if not stem:
                    continue
                total += m.file_size
                if total > 4 * settings.max_upload_bytes:
                    raise PayloadTooLarge(f"{display}: the set unpacks to more than "
                                          f"{4 * settings.max_upload_mb:g} MB")
                with zf.open(m) as src, open(root / parts[-2] / f"{stem}{suffix}", "wb") as dst:
                    shutil.copyfileobj(src, dst, 1 << 20)
    except (zipfile.BadZipFile, OSError, EOFError, RuntimeError):
        shutil.rmtree(root, ignore_errors=True)
        raise Invalid(f"{display}: the archive is damaged") from None
    except BaseException:
        shutil.rmtree(root, ignore_errors=True)
        raise
    return root
