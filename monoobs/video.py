"""Frame reading: any OpenCV-readable video, or a folder of numbered images.

Frames come as grayscale ``uint8`` (the paper converts RGB to grayscale before every feature)
or as RGB on request.  Sampling every Nth frame keeps exact frame indices; the frame count
reported in :class:`VideoInfo` is the number of frames the decoder actually delivered when that
was checked (``count_frames=True``), not the container header's guess; the header's count is
kept beside it (``header_frame_count``) so a caller can tell a truncated file (fewer frames
decode than the header lists) from a complete one.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

# FFmpeg's own log lines (e.g. "moov atom not found" for a broken mp4) go straight to the
# process's stderr beside this module's one-line VideoError; quiet unless the user set a level
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


class VideoError(ValueError):
    """A video or image folder could not be read; the message names the file and the cause."""


@dataclass(frozen=True)
class VideoInfo:
    """What a source holds: path, frame count, fps, size, and whether it is an image folder.

    ``frame_count`` is the decoded count when the frames were counted (``count_frames=True``),
    the container header's otherwise.  ``header_frame_count`` is what the container header
    lists (``None`` when it lists nothing usable; the image count for a folder).  ``fps`` comes
    from the decoded frames' timestamps when they were counted and the timestamps are usable,
    from the container header otherwise (25 when neither is usable); ``fps_source`` says which:
    ``"decoder"``, ``"header"`` or ``"default"``.
    """

    path: str
    frame_count: int
    fps: float
    width: int
    height: int
    is_image_folder: bool = False
    header_frame_count: int | None = None
    fps_source: str = "header"


@dataclass(frozen=True)
class Frame:
    """One decoded frame and its 0-based index in the source."""

    index: int
    image: np.ndarray


def natural_key(name: str) -> list[object]:
    """Sort key for file names with numbers in them: ``img2`` before ``img10``."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


def list_images(folder: str | os.PathLike[str]) -> list[Path]:
    """Image files of a folder in natural (numeric) order."""
    folder = Path(folder)
    files = [p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()]
    return sorted(files, key=lambda p: natural_key(p.name))


def _to_mode(bgr: np.ndarray, color: bool) -> np.ndarray:
    if bgr.ndim == 2:
        return cv2.cvtColor(bgr, cv2.COLOR_GRAY2RGB) if color else bgr
    if bgr.shape[2] == 4:
        bgr = cv2.cvtColor(bgr, cv2.COLOR_BGRA2BGR)
    if color:
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)


def _plausible_fps(fps: float) -> bool:
    return bool(np.isfinite(fps)) and 0 < fps <= 1000


def read_image(path: str | os.PathLike[str], *, color: bool = False) -> np.ndarray:
    """One image file as grayscale uint8 (or RGB with ``color=True``); ``VideoError`` if unreadable."""
    p = Path(path)
    if not p.is_file():
        raise VideoError(f"{p}: no such file")
    if p.stat().st_size == 0:
        raise VideoError(f"{p}: file is empty")
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise VideoError(f"{p}: not a readable image")
    if img.dtype != np.uint8:
        img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return _to_mode(img, color)


#: decoder threads of a sequential read (:meth:`VideoReader.frames`, :meth:`VideoReader.pairs`):
#: those reads run beside the feature compute (a decoder thread next to one worker, or the
#: main process next to the workers), where FFmpeg's frame threads only compete with it; one
#: thread decodes a 640x480 frame in ~0.9 ms of CPU against ~1.2 ms spread over three threads,
#: and the frames are the same bit for bit
STREAM_DECODER_THREADS = 1


def _open_stream(path: Path) -> cv2.VideoCapture:
    """A capture for a sequential read, on :data:`STREAM_DECODER_THREADS` decoder threads
    when the FFmpeg backend takes the setting (any backend otherwise)."""
    if STREAM_DECODER_THREADS > 0:
        cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG,
                               [cv2.CAP_PROP_N_THREADS, STREAM_DECODER_THREADS])
        if cap.isOpened():
            return cap
        cap.release()
    return cv2.VideoCapture(str(path))


class VideoReader:
    """Read frames from a video file or a folder of numbered images.

    Parameters
    ----------
    path : str or Path
        A video file OpenCV can decode, or a folder of images (natural sort order).
    color : bool
        Frames as RGB ``(H, W, 3)`` instead of grayscale ``(H, W)``.
    count_frames : bool
        Decode the whole video once to count the frames that really decode (the container's
        count can be wrong, e.g. for truncated files).  Image folders are always exact.

    Raises
    ------
    VideoError
        For a missing, empty, undecodable or frameless source.
    """

    def __init__(self, path: str | os.PathLike[str], *, color: bool = False,
                 count_frames: bool = False) -> None:
        self.path = Path(path)
        self.color = color
        self._images: list[Path] | None
        if not self.path.exists():
            raise VideoError(f"{self.path}: no such file or folder")
        if self.path.is_dir():
            self._images = list_images(self.path)
            if not self._images:
                raise VideoError(f"{self.path}: folder holds no images ({', '.join(IMAGE_SUFFIXES)})")
            first = read_image(self._images[0], color=True)
            self.info = VideoInfo(str(self.path), len(self._images), 25.0,
                                  first.shape[1], first.shape[0], is_image_folder=True,
                                  header_frame_count=len(self._images), fps_source="default")
            return
        self._images = None
        if self.path.stat().st_size == 0:
            raise VideoError(f"{self.path}: file is empty")
        cap = cv2.VideoCapture(str(self.path))
        try:
            if not cap.isOpened():
                raise VideoError(f"{self.path}: not a video OpenCV can open")
            ok, frame = cap.read()
            if not ok or frame is None:
                raise VideoError(f"{self.path}: no frames could be decoded")
            fps = float(cap.get(cv2.CAP_PROP_FPS))
            fps_source = "header"
            if not _plausible_fps(fps):
                fps, fps_source = 25.0, "default"
            raw_count = cap.get(cv2.CAP_PROP_FRAME_COUNT)
            header_count = int(raw_count) if np.isfinite(raw_count) and raw_count > 0 else None
            count = header_count or 0
            if count_frames or header_count is None:
                first_ms = float(cap.get(cv2.CAP_PROP_POS_MSEC))
                last_ms = first_ms
                count = 1
                while cap.grab():
                    count += 1
                    last_ms = float(cap.get(cv2.CAP_PROP_POS_MSEC))
                # the decoded frames' own timestamps: the mean rate over the frames that decode
                if count >= 2 and np.isfinite(first_ms) and np.isfinite(last_ms) \
                        and last_ms > first_ms:
                    measured = round((count - 1) * 1000.0 / (last_ms - first_ms), 3)
                    if _plausible_fps(measured):
                        fps, fps_source = measured, "decoder"
        finally:
            cap.release()
        self.info = VideoInfo(str(self.path), count, fps, frame.shape[1], frame.shape[0],
                              header_frame_count=header_count, fps_source=fps_source)

    # -- reading -----------------------------------------------------------------------------
    def __len__(self) -> int:
        return self.info.frame_count

    def frames(self, *, every: int = 1, start: int = 0, stop: int | None = None) -> Iterator[Frame]:
        """Yield frames ``start, start + every, ...`` below ``stop`` with their exact indices.

        Video files are decoded sequentially (``grab`` skips frames without converting them),
        so indices are exact even where seeking in the container is not.
        """
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        if start < 0:
            raise ValueError(f"start must be >= 0, got {start}")
        if self._images is not None:
            end = len(self._images) if stop is None else min(stop, len(self._images))
            for i in range(start, end, every):
                yield Frame(i, read_image(self._images[i], color=self.color))
            return
        cap = _open_stream(self.path)
        try:
            i = 0
            decoded_any = False
            while stop is None or i < stop:
                wanted = i >= start and (i - start) % every == 0
                if wanted:
                    ok, bgr = cap.read()
                    if not ok or bgr is None:
                        break
                    decoded_any = True
                    yield Frame(i, _to_mode(bgr, self.color))
                elif not cap.grab():
                    break
                i += 1
            if not decoded_any and start == 0:
                raise VideoError(f"{self.path}: no frames could be decoded")
        finally:
            cap.release()

    def pairs(self, *, every: int = 1, start: int = 0,
              stop: int | None = None) -> Iterator[tuple[Frame, np.ndarray | None]]:
        """Yield ``(frame, previous)`` for the sampled frames, ``previous`` being frame ``index - 1``.

        Optical flow needs the frame just before each sampled one (paper III.B.7: "two
        consecutive frames"); for index 0 ``previous`` is ``None``.  Frames that are neither
        sampled nor just before a sampled one are skipped with ``grab`` (not converted).
        """
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        if self._images is not None:
            end = len(self._images) if stop is None else min(stop, len(self._images))
            for i in range(start, end, every):
                prev = read_image(self._images[i - 1], color=self.color) if i > 0 else None
                yield Frame(i, read_image(self._images[i], color=self.color)), prev
            return
        cap = _open_stream(self.path)
        try:
            i = 0
            last: np.ndarray | None = None
            decoded_any = False
            while stop is None or i < stop:
                wanted = i >= start and (i - start) % every == 0
                before_wanted = (i + 1) >= start and (i + 1 - start) % every == 0
                if not cap.grab():
                    break
                if wanted or before_wanted:
                    ok, bgr = cap.retrieve()
                    if not ok or bgr is None:
                        break
                    img = _to_mode(bgr, self.color)
                    if wanted:
                        decoded_any = True
                        yield Frame(i, img), (last if i > 0 else None)
                    last = img
                else:
                    last = None
                i += 1
            if not decoded_any and start == 0:
                raise VideoError(f"{self.path}: no frames could be decoded")
        finally:
            cap.release()

    def read(self, index: int) -> np.ndarray:
        """The frame at ``index`` (decoding from the start for videos: exact, not fast)."""
        if index < 0:
            raise IndexError(f"frame index {index} < 0")
        for fr in self.frames(start=index, stop=index + 1):
            return fr.image
        raise IndexError(f"{self.path}: frame {index} does not exist ({self.info.frame_count} frames)")

    def sample_indices(self, every: int) -> list[int]:
        """The indices ``0, every, 2*every, ...`` of the sampled frames."""
        return list(range(0, self.info.frame_count, every))


def probe(path: str | os.PathLike[str]) -> VideoInfo:
    """Validate a source by decoding every frame; return its exact metadata or raise ``VideoError``."""
    return VideoReader(path, count_frames=True).info


def write_video(path: str | os.PathLike[str], frames: Iterator[np.ndarray] | list[np.ndarray], *,
                fps: float = 25.0) -> int:
    """Write RGB or grayscale uint8 frames to an ``.mp4`` (mp4v) or ``.avi`` (MJPG) file.

    Returns the number of frames written; raises ``VideoError`` when no writer can be opened.
    """
    p = Path(path)
    fourcc = cv2.VideoWriter.fourcc(*("MJPG" if p.suffix.lower() == ".avi" else "mp4v"))
    writer: cv2.VideoWriter | None = None
    n = 0
    try:
        for f in frames:
            if writer is None:
                h, w = f.shape[:2]
                writer = cv2.VideoWriter(str(p), fourcc, fps, (w, h), True)
                if not writer.isOpened():
                    raise VideoError(f"{p}: cannot open a video writer")
            bgr = cv2.cvtColor(f, cv2.COLOR_GRAY2BGR) if f.ndim == 2 else cv2.cvtColor(f, cv2.COLOR_RGB2BGR)
            writer.write(bgr)
            n += 1
    finally:
        if writer is not None:
            writer.release()
    return n
