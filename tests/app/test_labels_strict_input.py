"""Strict JSON integers and clear refusals of bad multipart file names (SQLite and PostgreSQL).

Each case gets a 4xx ``{"type", "detail"}`` naming the problem and leaves no row or file.
"""

from __future__ import annotations

import pytest

from app.models import Frame, Label, LabelHistory, Video


@pytest.mark.parametrize("cell", [
    {"row": True, "col": 0, "label": "wall"},
    {"row": "1", "col": 0, "label": "wall"},
    {"row": 0, "col": False, "label": "wall"},
    {"row": 0, "col": "0", "label": "wall"},
    {"row": 1.0, "col": 0, "label": "wall"},
])
def test_row_and_col_must_be_json_integers(ctx, project, video, cell):
    fid = video["frames"][0]["id"]
    r = ctx.client.put(f"/api/frames/{fid}/labels", json={"cells": [cell]},
                       headers=project["ann1"]["headers"])
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["type"] == "validation_error"
    field = "row" if not isinstance(cell["row"], int) or isinstance(cell["row"], bool) else "col"
    assert f"cells.0.{field}" in body["detail"] and "integer" in body["detail"]
    assert ctx.count(Label) == 0 and ctx.count(LabelHistory) == 0


def test_integer_row_and_col_still_work(ctx, project, video):
    fid = video["frames"][0]["id"]
    r = ctx.client.put(f"/api/frames/{fid}/labels", headers=project["ann1"]["headers"],
                       json={"cells": [{"row": 1, "col": 2, "label": "wall"}], "client_seq": 7})
    assert r.status_code == 200, r.text
    assert r.json()["cells"] == [{"row": 1, "col": 2, "label": "wall"}]
    assert r.json()["client_seq"] == 7


@pytest.mark.parametrize("body", [
    {"cells": [{"row": 0, "col": 0, "label": "wall"}], "client_seq": True},
    {"cells": [{"row": 0, "col": 0, "label": "wall"}], "client_seq": "3"},
])
def test_client_seq_must_be_an_integer(ctx, project, video, body):
    fid = video["frames"][0]["id"]
    r = ctx.client.put(f"/api/frames/{fid}/labels", json=body, headers=project["ann1"]["headers"])
    assert r.status_code == 422 and "client_seq" in r.json()["detail"]
    assert ctx.count(Label) == 0


@pytest.mark.parametrize("frame_id", [True, "1"])
def test_batch_frame_id_must_be_an_integer(ctx, project, video, frame_id):
    r = ctx.client.post("/api/labels/batch", headers=project["ann1"]["headers"], json={
        "frames": [{"frame_id": frame_id, "cells": [{"row": 0, "col": 0, "label": "wall"}]}]})
    assert r.status_code == 422 and "frame_id" in r.json()["detail"]
    assert ctx.count(Label) == 0


def _post(ctx, project, name, data, route="videos", extra=None):
    return ctx.client.post(f"/api/projects/{project['id']}/{route}",
                           files={"file": (name, data, "video/mp4")}, data=extra or {},
                           headers=project["admin"]["headers"])


def _nothing_stored(ctx):
    assert ctx.count(Video) == 0 and ctx.count(Frame) == 0
    assert ctx.files() == [], ctx.files()


@pytest.mark.parametrize("route, extra", [("videos", None), ("import-set", {"annotator": "gt"})])
def test_file_part_without_a_name(ctx, project, small_video, route, extra):
    """httpx drops an empty file name, so the part reaches the server as a plain field."""
    r = _post(ctx, project, "", small_video.read_bytes(), route, extra)
    assert r.status_code == 400, r.text
    assert r.json()["type"] == "bad_request" and "file name is missing" in r.json()["detail"]
    _nothing_stored(ctx)


def _raw_multipart(ctx, project, disposition: bytes, data: bytes):
    b = b"xyzBOUNDARYxyz"
    body = (b"--" + b + b"\r\nContent-Disposition: " + disposition + b"\r\n"
            b"Content-Type: video/mp4\r\n\r\n" + data + b"\r\n--" + b + b"--\r\n")
    return ctx.client.post(f"/api/projects/{project['id']}/videos", content=body,
                           headers={**project["admin"]["headers"],
                                    "content-type": f"multipart/form-data; boundary={b.decode()}"})


def test_file_part_with_an_empty_file_name(ctx, project, small_video):
    r = _raw_multipart(ctx, project, b'form-data; name="file"; filename=""',
                       small_video.read_bytes())
    assert r.status_code == 400, r.text
    assert "file name is missing" in r.json()["detail"]
    _nothing_stored(ctx)


@pytest.mark.parametrize("length", [201, 5000, 40_000])
def test_file_name_too_long(ctx, project, small_video, length):
    name = "a" * (length - 4) + ".mp4"
    r = _post(ctx, project, name, small_video.read_bytes())
    assert r.status_code == 400, r.text
    body = r.json()
    assert body["type"] == "bad_request" and "file name is too long" in body["detail"]
    assert "MultipartParseError" not in body["detail"] and len(body["detail"]) < 300
    _nothing_stored(ctx)


def test_file_name_of_200_characters_is_accepted(ctx, project, small_video):
    name = "a" * 196 + ".mp4"
    r = _post(ctx, project, name, small_video.read_bytes())
    assert r.status_code == 201, r.text
    assert r.json()["original_name"] == name
