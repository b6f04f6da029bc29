"""Stream a multipart upload straight to a temp file in the data dir, enforcing the size limit.

Starlette's form parser spools files to the system temp dir and only then lets us look at the
size; this parser writes the ``file`` part to ``data_dir/tmp`` as it arrives and stops at the
limit, so an over-limit upload never fills a disk.
"""

from __future__ import annotations

import hashlib
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from fastapi import Request
from python_multipart.exceptions import MultipartParseError
from python_multipart.multipart import MultipartParser, parse_options_header

from app.config import Settings
from app.errors import BadRequest, Invalid, PayloadTooLarge, UnsupportedMedia
from app.videos.service import MAX_FILE_NAME, check_file_name

MAX_FIELD = 64 * 1024
#: the longest header line of a part: room for a file name far over ``MAX_FILE_NAME`` (so it
#: is refused with that reason) without buffering unbounded headers
MAX_HEADER = 16 * 1024


def _parser(boundary: bytes, callbacks: dict) -> MultipartParser:
    try:
        return MultipartParser(boundary, callbacks,  # type: ignore[arg-type]
                               max_header_size=MAX_HEADER)
    except TypeError:  # python-multipart before the header limit: no limit to raise
        return MultipartParser(boundary, callbacks)  # type: ignore[arg-type]

UPLOAD_OPENAPI = {
    "requestBody": {
        "required": True,
        "content": {"multipart/form-data": {"schema": {
            "type": "object", "required": ["file"],
            "properties": {
                "file": {"type": "string", "format": "binary",
                         "description": "a video (.mp4, .avi, ...) or a .zip of images"},
                "every": {"type": "integer", "minimum": 1, "maximum": 100000,
                          "description": "sampling step (default: the project's)"},
            }}}},
    }
}


IMPORT_SET_OPENAPI = {
    "requestBody": {
        "required": True,
        "content": {"multipart/form-data": {"schema": {
            "type": "object", "required": ["file", "annotator"],
            "properties": {
                "file": {"type": "string", "format": "binary",
                         "description": "a .zip holding images/STEM.png|jpg and masks/STEM.png"},
                "annotator": {"type": "string", "pattern": "^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$",
                              "description": "whose labels the masks become"},
            }}}},
    }
}


@dataclass
class Upload:
    path: Path | None = None
    filename: str | None = None
    size: int = 0
    fields: dict[str, str] = field(default_factory=dict)
    #: sha256 of the file part, updated as it streams in (no second read of the file)
    hasher: hashlib._Hash = field(default_factory=hashlib.sha256)

    @property
    def sha256(self) -> str:
        """The hex sha256 of the received file (of nothing if there was no file part)."""
        return self.hasher.hexdigest()

    @property
    def file_path(self) -> Path:
        if self.path is None:
            raise Invalid("multipart field 'file' (a file) is required")
        return self.path

    @property
    def file_name(self) -> str:
        return self.filename or ""

    def discard(self) -> None:
        if self.path is not None:
            self.path.unlink(missing_ok=True)


async def receive_upload(request: Request, settings: Settings, *, file_field: str = "file") -> Upload:
    """Parse the request body; the file lands in ``data_dir/tmp``; raise a 4xx on bad input."""
    ctype, params = parse_options_header(request.headers.get("content-type", ""))
    if ctype != b"multipart/form-data" or not params.get(b"boundary"):
        raise UnsupportedMedia("send the file as multipart/form-data with a 'file' field")
    limit = settings.max_upload_bytes
    declared = request.headers.get("content-length")
    if declared and declared.isdigit() and int(declared) > limit + MAX_FIELD:
        raise PayloadTooLarge(f"upload larger than {settings.max_upload_mb:g} MB")
    settings.tmp_dir.mkdir(parents=True, exist_ok=True)
    up = Upload()
    state: dict = {"hname": b"", "hval": b"", "headers": {}, "kind": None, "name": "",
                   "buf": bytearray(), "fh": None}

    def on_part_begin() -> None:
        state.update(headers={}, kind=None, name="", buf=bytearray())

    def on_header_field(data: bytes, start: int, end: int) -> None:
        state["hname"] += data[start:end]

    def on_header_value(data: bytes, start: int, end: int) -> None:
        state["hval"] += data[start:end]

    def on_header_end() -> None:
        state["headers"][state["hname"].decode("latin-1").lower()] = state["hval"]
        state["hname"], state["hval"] = b"", b""

    def on_headers_finished() -> None:
        disp, opts = parse_options_header(state["headers"].get("content-disposition", b""))
        name = opts.get(b"name", b"").decode("utf-8", "replace")
        state["name"] = name
        if name == file_field and not opts.get(b"filename"):
            # a file part without a file name (httpx and some clients drop an empty one, so it
            # would otherwise be read as a text field and refused as "too large")
            check_file_name("")
        if b"filename" in opts:
            if name != file_field or up.path is not None:
                state["kind"] = "skip"
                return
            try:
                fname = opts[b"filename"].decode("utf-8")
            except UnicodeDecodeError:
                raise BadRequest("the file name is not valid UTF-8: rename the file (or send "
                                 "its name UTF-8 encoded)") from None
            up.filename = check_file_name(fname)
            up.path = settings.tmp_dir / f"upload-{uuid.uuid4().hex}"
            state["fh"] = open(up.path, "wb")  # noqa: SIM115 - closed in on_part_end/finally
            state["kind"] = "file"
        else:
            state["kind"] = "field"

    def on_part_data(data: bytes, start: int, end: int) -> None:
        kind = state["kind"]
        if kind == "file":
            up.size += end - start
            if up.size > limit:
                raise PayloadTooLarge(f"upload larger than {settings.max_upload_mb:g} MB")
            state["fh"].write(data[start:end])
            up.hasher.update(data[start:end])
        elif kind == "field":
            state["buf"] += data[start:end]
            if len(state["buf"]) > MAX_FIELD:
                raise PayloadTooLarge("a form field is too large")

    def on_part_end() -> None:
        if state["kind"] == "file":
            state["fh"].close()
            state["fh"] = None
        elif state["kind"] == "field":
            up.fields[state["name"]] = state["buf"].decode("utf-8", "replace")

    parser = _parser(params[b"boundary"], {
        "on_part_begin": on_part_begin, "on_part_data": on_part_data, "on_part_end": on_part_end,
        "on_header_field": on_header_field, "on_header_value": on_header_value,
        "on_header_end": on_header_end, "on_headers_finished": on_headers_finished})
    try:
        async for chunk in request.stream():
            parser.write(chunk)
        parser.finalize()
    except (PayloadTooLarge, BadRequest, UnsupportedMedia):
        _close(state)
        up.discard()
        raise
    except MultipartParseError as exc:
        _close(state)
        up.discard()
        if "header size" in str(exc):
            raise BadRequest(f"a multipart part's header is longer than {MAX_HEADER // 1024} KB: "
                             f"the file name is too long (at most {MAX_FILE_NAME} characters)"
                             ) from None
        raise BadRequest(f"malformed multipart body: {type(exc).__name__}") from None
    except Exception as exc:  # the parser's own errors on malformed bodies
        _close(state)
        up.discard()
        raise BadRequest(f"malformed multipart body: {type(exc).__name__}") from None
    _close(state)
    if up.path is None:
        raise Invalid(f"multipart field {file_field!r} (a file) is required")
    return up


def every_field(up: Upload) -> int | None:
    """The upload form's ``every`` (sampling step): ``None`` when absent or blank (the
    project's step is used); :class:`Invalid` unless it is an integer (its range is checked
    where the video is ingested).  The API and the project page's form both use this."""
    value = up.fields.get("every")
    if value is None or value.strip() == "":
        return None
    try:
        return int(value)
    except ValueError:
        raise Invalid(f"every must be an integer, got {value[:20]!r}") from None


def _close(state: dict) -> None:
    if state.get("fh") is not None:
        state["fh"].close()
        state["fh"] = None
