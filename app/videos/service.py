"""Videos and image sets: validate by decoding, extract the sampled frames once, then commit.

Every upload is stored under a generated name in ``data_dir``; the uploader's file name is kept
only as display text.  On any failure the temp files, extracted frames and rows are removed.

Why ~490 lines in one module: every way a video or image set comes in (upload, zip, server
folder, the extract job) runs through the same checks (name, content, pixels, completeness)
and the one extractor; split, the checks would drift apart between the ways in.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import uuid
import warnings
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from PIL import Image
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.assignments.service import rebalance_assignments
from app.config import Settings
from app.db import write_transaction
from app.errors import BadRequest, Invalid, NotFound, PayloadTooLarge, UnsupportedMedia
from app.models import Frame, Project, User, Video
from app.policy import can_see_project
from monoobs.grid import grid_shape
from monoobs.video import (
    IMAGE_SUFFIXES,
    VideoError,
    VideoInfo,
    VideoReader,
    list_images,
    read_image,
)

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")
ARCHIVE_SUFFIXES = (".zip",)
#: the longest uploader's file name kept as display text
MAX_FILE_NAME = 200
_BAD_NAME = re.compile(r"[\x00-\x1f\x7f<>\"'&`/\\]")


def check_file_name(name: str | None) -> str:
    """The uploader's file name if harmless as display text; ``BadRequest`` otherwise.

    Names holding a path (``/``, ``\\``, a leading ``..``), control characters or HTML/quote
    characters are refused outright rather than silently rewritten.
    """
    if not name:
        raise BadRequest("the file name is missing: send the file part with a file name, "
                         "e.g. filename=\"clip.mp4\"")
    if len(name) > MAX_FILE_NAME:
        raise BadRequest(f"the file name is too long: {len(name)} characters, at most "
                         f"{MAX_FILE_NAME}")
    # no separators are allowed, so ".." can only be the whole name (or lead it): refuse that,
    # not a harmless "my..video.mp4"
    if name.startswith("..") or _BAD_NAME.search(name):
        raise BadRequest("file name not allowed: use a plain name without path separators, "
                         "'..', control characters or any of < > \" ' & `")
    suffix = Path(name).suffix.lower()
    if suffix not in VIDEO_SUFFIXES + ARCHIVE_SUFFIXES:
        raise UnsupportedMedia(f"unsupported file type {suffix or '(none)'!r}; expected a video "
                               f"({', '.join(VIDEO_SUFFIXES)}) or a .zip of images")
    return name


#: leading bytes of still-image formats (and a zip), to refuse one under a video name
_MAGIC: tuple[tuple[bytes, str], ...] = (
    (b"\x89PNG\r\n\x1a\n", "a still image (PNG)"), (b"\xff\xd8\xff", "a still image (JPEG)"),
    (b"GIF87a", "a still image (GIF)"), (b"GIF89a", "a still image (GIF)"),
    (b"BM", "a still image (BMP)"), (b"II*\x00", "a still image (TIFF)"),
    (b"MM\x00*", "a still image (TIFF)"), (b"PK\x03\x04", "a zip archive"),
)


def check_content(path: Path, name: str) -> None:
    """``UnsupportedMedia`` when the file's leading bytes contradict its name's claim.

    OpenCV reads a PNG or JPEG as a one-frame "video", so a still image renamed ``.mp4``
    would be stored as a video; a zip under a video name, or anything but a zip under
    ``.zip``, is refused the same way.
    """
    with open(path, "rb") as f:
        head = f.read(16)
    suffix = Path(name).suffix.lower()
    what = next((label for magic, label in _MAGIC if head.startswith(magic)), None)
    if head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        what = "a still image (WebP)"
    if suffix in VIDEO_SUFFIXES and what is not None:
        raise UnsupportedMedia(f"{name}: {what} under a video name ({suffix}); upload a video, "
                               f"or images as a .zip")
    if suffix in ARCHIVE_SUFFIXES and not head.startswith((b"PK\x03\x04", b"PK\x05\x06")):
        raise UnsupportedMedia(f"{name}: not a zip archive"
                               + (f" ({what} under a .zip name)" if what else ""))


def check_pixels(settings: Settings, width: int, height: int, where: str) -> None:
    """``PayloadTooLarge`` when ``width x height`` exceeds ``settings.max_image_pixels``
    (checked from a header before anything is decoded: a decoded frame costs 3 bytes a pixel)."""
    if width * height > settings.max_image_pixels:
        raise PayloadTooLarge(f"{where}: {width}x{height} is {width * height / 1e6:.1f} million "
                              f"pixels, more than the limit of "
                              f"{settings.max_image_pixels / 1e6:g} million "
                              f"(MONOOBS_MAX_IMAGE_PIXELS)")


def check_image_header(settings: Settings, path: Path, where: str) -> None:
    """Read an image file's size from its header only (Pillow opens lazily: ``.size`` without
    ``.load()``) and refuse it before it is decoded when it has too many pixels;
    ``Invalid`` when no image header can be read."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path) as im:
                width, height = im.size
    except Image.DecompressionBombError:  # over Pillow's own limit (179 million pixels)
        raise PayloadTooLarge(f"{where}: the image has more pixels than the limit of "
                              f"{settings.max_image_pixels / 1e6:g} million "
                              f"(MONOOBS_MAX_IMAGE_PIXELS)") from None
    except (OSError, ValueError, SyntaxError):
        raise Invalid(f"{where}: not a readable image") from None
    check_pixels(settings, width, height, where)


def check_video_header(settings: Settings, path: Path, display: str) -> None:
    """The container's frame width and height (OpenCV's properties, read when it opens,
    before a frame is decoded) against ``settings.max_image_pixels``."""
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            return  # the reader says why it cannot be read
        width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH) or 0)
        height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT) or 0)
    finally:
        cap.release()
    check_pixels(settings, width, height, display)


#: frames a container header may list beyond those that decode before the file counts as
#: truncated (some muxers count one frame too many, e.g. a trailing empty packet)
HEADER_COUNT_SLACK = 1


def check_complete(info: VideoInfo, display: str) -> None:
    """``Invalid`` when fewer frames decode than the container header lists (beyond the slack).

    A file cut short (an interrupted copy or upload) still opens and its first part decodes,
    but its header, written before the cut (e.g. an mp4 with the ``moov`` atom first, or an
    AVI's index header), still promises every frame.
    """
    if info.is_image_folder or info.header_frame_count is None:
        return
    if info.frame_count < info.header_frame_count - HEADER_COUNT_SLACK:
        raise Invalid(f"{display}: video is truncated or damaged: its header lists "
                      f"{info.header_frame_count} frames but only {info.frame_count} decode")


@dataclass
class Extracted:
    folder: Path           # data_dir/frames/<uuid>
    frames: list[dict]     # index, stem, image_path, width, height, rows, cols
    frame_count: int
    fps: float
    width: int
    height: int


def public_message(msg: str, path: Path, display: str) -> str:
    """A reader's message with the file's server path replaced by ``display`` (its name for
    the user).  The resolved path goes first: the path as given may be a suffix of it."""
    return msg.replace(str(path.resolve()), display).replace(str(path), display)


def _write_frame(folder: Path, name: str, rgb: np.ndarray, fmt: str) -> None:
    img = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR) if rgb.ndim == 3 else rgb
    if not cv2.imwrite(str(folder / name), img):
        raise OSError(f"could not write frame {name}")


#: the frame just before a sampled frame (its index - 1, for optical flow) is stored beside it as
#: ``NNNNNN.prev.EXT`` next to ``NNNNNN.EXT``; no row holds it, so it goes with its folder
PREV_TAG = ".prev"


def prev_name(name: str) -> str:
    """``000050.png`` -> ``000050.prev.png``: the file of the frame before a sampled frame."""
    p = Path(name)
    return str(p.with_name(f"{p.stem}{PREV_TAG}{p.suffix}"))


def _write_prev(folder: Path, index: int, name: str, rgb: np.ndarray, fmt: str) -> None:
    """Store frame ``index - 1`` beside frame ``index``; a hard link when that frame was itself
    sampled (``every=1``), so nothing is stored twice."""
    target = folder / prev_name(name)
    sibling = folder / f"{index - 1:06d}.{fmt}"
    if sibling.is_file():
        try:
            os.link(sibling, target)
            return
        except OSError:
            pass
    _write_frame(folder, target.name, rgb, fmt)


def _extract(settings: Settings, source: Path, display: str, every: int, cell_size: int,
             stems: list[str] | None = None, prevs: dict[int, Path] | None = None,
             prev_display: dict[int, str] | None = None,
             progress: Callable[[int, int | None], None] | None = None) -> Extracted:
    """Decode ``source``, write its sampled frames and, for a video, the frame before each
    (index - 1; none for frame 0).  An image folder has no frame before another unless
    ``prevs`` gives one (image index -> file), as a labelled set's ``prev/`` does.
    ``progress(done, total)`` is called per sampled frame (the extract job's progress)."""
    if source.is_dir():
        for image in list_images(source):
            check_image_header(settings, image, f"{display}: {image.name}")
    else:
        check_video_header(settings, source, display)
    try:
        info = VideoReader(source, count_frames=True).info
    except VideoError as exc:
        raise Invalid(f"not a readable video: {public_message(str(exc), source, display)}") from None
    check_complete(info, display)
    total = len(range(0, max(info.frame_count, 0), max(every, 1)))
    try:
        grid_shape(info.height, info.width, cell_size=cell_size)
    except ValueError as exc:
        raise Invalid(f"{display}: {exc}") from None
    fmt = "jpg" if settings.frame_format.lower() in ("jpg", "jpeg") else "png"
    folder = settings.frames_dir / uuid.uuid4().hex
    folder.mkdir(parents=True)
    frames: list[dict] = []
    pairs: Iterator[tuple[Any, np.ndarray | None]]
    if info.is_image_folder:
        pairs = ((fr, None) for fr in VideoReader(source, color=True).frames(every=every))
    else:
        pairs = VideoReader(source, color=True).pairs(every=every)
    try:
        for fr, prev in pairs:
            h, w = fr.image.shape[:2]
            try:
                g = grid_shape(h, w, cell_size=cell_size)
            except ValueError as exc:
                raise Invalid(f"{display}: frame {fr.index}: {exc}") from None
            stem = stems[fr.index] if stems else f"{fr.index:06d}"
            name = f"{fr.index:06d}.{fmt}"
            _write_frame(folder, name, fr.image, fmt)
            if prevs is not None and fr.index in prevs:
                where = (prev_display or {}).get(fr.index, f"prev of frame {fr.index}")
                check_image_header(settings, prevs[fr.index], f"{display}: {where}")
                try:
                    prev = read_image(prevs[fr.index], color=True)
                except VideoError as exc:
                    raise Invalid(f"{display}: {where}: "
                                  f"{public_message(str(exc), prevs[fr.index], where)}") from None
                if prev.shape[:2] != (h, w):
                    raise Invalid(f"{display}: {where} is {prev.shape[1]}x{prev.shape[0]}, "
                                  f"its frame {w}x{h}")
                _write_frame(folder, prev_name(name), prev, fmt)
            elif prev is not None:
                _write_prev(folder, fr.index, name, prev, fmt)
            frames.append({"index": fr.index, "stem": stem, "image_path": f"{folder.name}/{name}",
                           "width": w, "height": h, "rows": g.rows, "cols": g.cols})
            if progress is not None:
                progress(len(frames), max(total, len(frames)))
    except VideoError as exc:
        shutil.rmtree(folder, ignore_errors=True)
        raise Invalid(f"not a readable video: {public_message(str(exc), source, display)}") from None
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        raise
    if not frames:
        shutil.rmtree(folder, ignore_errors=True)
        raise Invalid(f"{display}: no frames could be decoded")
    return Extracted(folder, frames, info.frame_count, info.fps, info.width, info.height)


def _in_prev(member: str) -> bool:
    parts = Path(member.replace("\\", "/")).parts
    return len(parts) >= 2 and parts[-2] == "prev"


@dataclass
class _Unzipped:
    folder: Path                   # the images under generated names, in natural order
    stems: list[str]
    prevs: dict[int, Path]         # image index -> the frame before it (from the zip's prev/)
    prev_names: dict[int, str]     # image index -> "prev/NAME" for messages


def _unzip_images(settings: Settings, archive: Path, display: str) -> _Unzipped:
    """Extract the images of a zip (flattened, under generated names) into a temp folder.

    Images in a folder named ``prev`` are not frames: ``prev/STEM.png`` is the frame before
    the image ``STEM`` (any folder), as in a labelled set; one without such an image is ignored.
    """
    from monoobs.video import natural_key

    try:
        zf = zipfile.ZipFile(archive)
    except (zipfile.BadZipFile, OSError):
        raise Invalid(f"{display}: not a readable zip archive") from None
    with zf:
        every_image = [m for m in zf.infolist() if not m.is_dir()
                       and Path(m.filename).suffix.lower() in IMAGE_SUFFIXES
                       and not Path(m.filename).name.startswith(".")]
        members = [m for m in every_image if not _in_prev(m.filename)]
        prev_members = {Path(m.filename).stem: m for m in every_image if _in_prev(m.filename)}
        if not members:
            raise Invalid(f"{display}: the archive holds no images ({', '.join(IMAGE_SUFFIXES)})")
        if len(members) > settings.max_zip_images:
            raise PayloadTooLarge(f"{display}: more than {settings.max_zip_images} images")
        total = sum(m.file_size for m in every_image)
        if total > 4 * settings.max_upload_bytes:
            raise PayloadTooLarge(f"{display}: the images unpack to more than "
                                  f"{4 * settings.max_upload_mb:g} MB")
        members.sort(key=lambda m: natural_key(Path(m.filename).name))
        folder = settings.tmp_dir / f"unzip-{uuid.uuid4().hex}"
        folder.mkdir(parents=True)
        (folder / "prev").mkdir()
        stems = []
        prevs: dict[int, Path] = {}
        prev_names: dict[int, str] = {}
        try:
            for i, m in enumerate(members):
                target = folder / f"{i:06d}{Path(m.filename).suffix.lower()}"
                with zf.open(m) as src, open(target, "wb") as dst:
                    shutil.copyfileobj(src, dst, 1 << 20)
                stems.append(re.sub(r"[^A-Za-z0-9_.-]", "_", Path(m.filename).stem)[:100] or f"{i:06d}")
                pm = prev_members.get(Path(m.filename).stem)
                if pm is not None:
                    ptarget = folder / "prev" / f"{i:06d}{Path(pm.filename).suffix.lower()}"
                    with zf.open(pm) as src, open(ptarget, "wb") as dst:
                        shutil.copyfileobj(src, dst, 1 << 20)
                    prevs[i] = ptarget
                    prev_names[i] = "prev/" + re.sub(r"[^A-Za-z0-9_.-]", "_",
                                                     Path(pm.filename).name)[:100]
        except (zipfile.BadZipFile, OSError, EOFError, RuntimeError):
            shutil.rmtree(folder, ignore_errors=True)
            raise Invalid(f"{display}: the archive is damaged") from None
    return _Unzipped(folder, stems, prevs, prev_names)


def file_sha256(path: Path) -> str:
    """The hex sha256 of a file, read in 1 MB chunks (never whole into memory)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def duplicates_of(session: Session, video: Video) -> list[Video]:
    """The project's other videos with the same content (same non-empty sha256), oldest first.

    Parameters
    ----------
    session : Session
        Any session.
    video : Video
        The video whose twins are wanted.

    Returns
    -------
    list of Video
        Empty when the video's hash is unknown (``""``) or unique in its project.
    """
    if not video.sha256:
        return []
    return list(session.scalars(select(Video).where(
        Video.project_id == video.project_id, Video.sha256 == video.sha256,
        Video.id != video.id).order_by(Video.id)))


def _save_rows(session: Session, project: Project, ex: Extracted, *, original_name: str,
               stored_name: str, kind: str, every: int, size: int, sha256: str = "") -> Video:
    """Insert the video, its frames and their assignments in one transaction."""
    try:
        with write_transaction(session):
            video = Video(project_id=project.id, original_name=original_name, stored_name=stored_name,
                          kind=kind, frame_count=ex.frame_count, fps=ex.fps, width=ex.width,
                          height=ex.height, every=every, size_bytes=size, sha256=sha256)
            session.add(video)
            session.flush()
            session.add_all([Frame(video_id=video.id, **f) for f in ex.frames])
            session.flush()
            rebalance_assignments(session, project)
    except BaseException:
        shutil.rmtree(ex.folder, ignore_errors=True)
        raise
    return video


def ingest_upload(session: Session, settings: Settings, project: Project, tmp_path: Path, *,
                  original_name: str, every: int | None = None, sha256: str | None = None
                  ) -> Video:
    """Validate an uploaded file (already streamed to ``tmp_path``), extract frames, store rows.

    ``tmp_path`` is moved into ``data_dir/uploads`` on success and deleted on failure.
    ``sha256``: the file's hash as computed while it streamed in (:class:`app.uploads.Upload`);
    read from the file in chunks when not given.  :func:`duplicates_of` then finds the
    project's earlier uploads of the same content.
    """
    check_file_name(original_name)
    is_zip = Path(original_name).suffix.lower() in ARCHIVE_SUFFIXES
    if every is not None and not 1 <= every <= 100_000:
        raise Invalid(f"every must be in 1..100000, got {every}")
    step = every or (1 if is_zip else project.every)
    unzipped: Path | None = None
    try:
        size = tmp_path.stat().st_size
        if size == 0:
            raise Invalid(f"{original_name}: file is empty")
        if size > settings.max_upload_bytes:
            raise PayloadTooLarge(f"upload larger than {settings.max_upload_mb:g} MB")
        check_content(tmp_path, original_name)
        digest = sha256 or file_sha256(tmp_path)
        if is_zip:
            uz = _unzip_images(settings, tmp_path, original_name)
            unzipped = uz.folder
            ex = _extract(settings, unzipped, original_name, step, project.cell_size, uz.stems,
                          uz.prevs, uz.prev_names)
        else:
            ex = _extract(settings, tmp_path, original_name, step, project.cell_size)
        stored = f"{uuid.uuid4().hex}{Path(original_name).suffix.lower()}"
        video = _save_rows(session, project, ex, original_name=original_name, stored_name=stored,
                           kind="images" if is_zip else "video", every=step, size=size,
                           sha256=digest)
        settings.uploads_dir.mkdir(parents=True, exist_ok=True)
        tmp_path.replace(settings.uploads_dir / stored)
        return video
    finally:
        tmp_path.unlink(missing_ok=True)
        if unzipped is not None:
            shutil.rmtree(unzipped, ignore_errors=True)


def extract_upload(settings: Settings, stored: Path, original_name: str, every: int,
                   cell_size: int, *, progress: Callable[[int, int | None], None]) -> Extracted:
    """The extract job's compute (run in a pool worker): decode a stored upload (a video, or a
    zip of images) and write its sampled frames; the rows are saved when the job publishes."""
    is_zip = Path(original_name).suffix.lower() in ARCHIVE_SUFFIXES
    if not is_zip:
        return _extract(settings, stored, original_name, every, cell_size, progress=progress)
    uz = _unzip_images(settings, stored, original_name)
    try:
        return _extract(settings, uz.folder, original_name, every, cell_size, uz.stems, uz.prevs,
                        uz.prev_names, progress=progress)
    finally:
        shutil.rmtree(uz.folder, ignore_errors=True)


def save_upload_rows(session: Session, project: Project, ex: Extracted, *, original_name: str,
                     stored_name: str, every: int, size: int, sha256: str = "") -> Video:
    """The rows of an extracted upload (joins the enclosing write transaction)."""
    kind = "images" if Path(original_name).suffix.lower() in ARCHIVE_SUFFIXES else "video"
    return _save_rows(session, project, ex, original_name=original_name, stored_name=stored_name,
                      kind=kind, every=every, size=size, sha256=sha256)


def ingest_folder(session: Session, settings: Settings, project: Project, source: Path, *,
                  display_name: str, kind: str = "video", every: int | None = None,
                  stems: list[str] | None = None) -> Video:
    """Like :func:`ingest_upload` for a server-side video file or image folder (CLI, demo).

    A video file is copied into ``data_dir/uploads`` as an upload is kept (prediction jobs
    and the training job's self-training step read it there); an image folder is not kept.
    All or nothing: a failure leaves neither rows nor files."""
    step = every or (1 if source.is_dir() else project.every)
    ex = _extract(settings, source, display_name, step, project.cell_size, stems)
    if source.is_dir() or kind != "video":
        return save_extracted(session, project, ex, original_name=display_name, kind=kind,
                              every=step, sha256="" if source.is_dir() else file_sha256(source))
    stored = f"{uuid.uuid4().hex}{source.suffix.lower()}"
    target = settings.uploads_dir / stored
    partial = settings.uploads_dir / f".{stored}.part"
    try:
        settings.uploads_dir.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source, partial)
        video = _save_rows(session, project, ex, original_name=display_name[:255],
                           stored_name=stored, kind=kind, every=step,
                           size=partial.stat().st_size, sha256=file_sha256(source))
    except BaseException:
        shutil.rmtree(ex.folder, ignore_errors=True)
        partial.unlink(missing_ok=True)
        raise
    partial.replace(target)
    return video


def extract_folder(settings: Settings, project: Project, source: Path, *, error_name: str,
                   every: int = 1, stems: list[str] | None = None,
                   prevs: dict[int, Path] | None = None,
                   prev_names: dict[int, str] | None = None) -> Extracted:
    """Decode ``source`` and write its sampled frames into ``DATA/frames/<uuid>/`` (no rows).

    ``prevs`` (image index -> file) gives an image folder's frames the frame before each
    (stored as ``NNNNNN.prev.EXT``; a video's are taken from the video itself).  Messages name
    the source ``error_name`` (and a prev file by ``prev_names``), never a server path.  The
    caller stores the result with :func:`save_extracted` or removes ``.folder``.
    """
    return _extract(settings, source, error_name, every, project.cell_size, stems, prevs,
                    prev_names)


def save_extracted(session: Session, project: Project, ex: Extracted, *, original_name: str,
                   kind: str, every: int, sha256: str = "") -> Video:
    """The rows of an extracted server-side source (joins an enclosing write transaction)."""
    return _save_rows(session, project, ex, original_name=original_name[:255], stored_name="",
                      kind=kind, every=every, size=0, sha256=sha256)


def image_stems(folder: Path) -> list[str]:
    return [p.stem for p in list_images(folder)]


# -- reading --------------------------------------------------------------------------------------
def get_video(session: Session, user: User, video_id: int) -> Video:
    video = session.get(Video, video_id)
    if video is None or not can_see_project(session, user, video.project):
        raise NotFound(f"video {video_id} not found")
    return video


def project_videos(session: Session, project: Project) -> list[Video]:
    return list(session.scalars(select(Video).where(Video.project_id == project.id)
                                .order_by(Video.id)))


def count_frames(session: Session, video: Video) -> int:
    """The number of sampled frames of ``video``."""
    n = session.scalar(select(func.count()).select_from(Frame).where(Frame.video_id == video.id))
    return int(n or 0)


def video_frames(session: Session, video: Video) -> list[Frame]:
    return list(session.scalars(select(Frame).where(Frame.video_id == video.id)
                                .order_by(Frame.index)))
