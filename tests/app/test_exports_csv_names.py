"""The CSV / JSON exports give the video's id and file name, and times in UTC with ``Z``."""

from __future__ import annotations

import csv
import io
import re


def test_csv_gives_video_id_and_name_and_utc_times(ctx, project, video):
    f = video["frames"][0]
    r = ctx.client.put(f"/api/frames/{f['id']}/labels",
                       json={"cells": [{"row": 0, "col": 1, "label": "object"}]},
                       headers=project["ann1"]["headers"])
    assert r.status_code == 200
    body = ctx.client.get(f"/api/projects/{project['id']}/export.csv",
                          headers=project["rev"]["headers"]).text
    rows = list(csv.DictReader(io.StringIO(body)))
    assert body.splitlines()[0] == ("project,video,video_name,frame_index,row,col,annotator,"
                                    "label,time,source")
    assert len(rows) == 1
    row = rows[0]
    assert row["video"] == str(video["video"]["id"]) and row["video_name"] == "clip.mp4"
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d(\.\d+)?Z", row["time"]), row["time"]
    data = ctx.client.get(f"/api/projects/{project['id']}/export.json",
                          headers=project["rev"]["headers"]).json()
    (label,) = data["labels"]
    assert label["video_name"] == "clip.mp4" and label["time"].endswith("Z")
    assert label["time"] == row["time"]
