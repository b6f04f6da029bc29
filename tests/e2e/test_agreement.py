"""Agreement report and adjudication in real Chromium (issue #10).

Own live server (the shared ``site`` has no reviewer): the e2e project (blind, overlap 2, three
real bedroom frames) plus a reviewer.  Two annotators label overlapping cells through the
annotation page; the report shows the kappa the library computes on the exported CSV; the
heatmap has one cell per pair; adjudicating cells changes the exported consensus masks.
Screenshots go to /work/evidence/h4b/.
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Iterator
from pathlib import Path

import cv2
import httpx
import numpy as np
import pytest
from playwright.sync_api import expect

from monoobs.agreement import agreement_report
from monoobs.agreement.io import read_export_csv
from tests.e2e.conftest import _log_in, _seed, _source_frames
from tests.e2e.pages import Account, Annotator, Site

pytestmark = pytest.mark.e2e

EVIDENCE = Path("/work/evidence/h4b")
SIZES = [(1366, 768), (1920, 1080)]


@pytest.fixture(scope="module")
def agree_site(data_dir, tmp_path_factory, chromium) -> Iterator[tuple[Site, Account, int]]:
    from app.config import Settings
    from app.db import make_engine, make_session_factory
    from app.users import service as user_svc
    from tests.live_server import start_live_server, stop

    root = tmp_path_factory.mktemp("e2e-agree")
    data = root / "data"
    accounts, frames, cell_size = _seed(data, _source_frames(data_dir, root / "source"))
    engine = make_engine(Settings(data_dir=data, database_url=None))
    with make_session_factory(engine)() as s:
        from app.models import Project
        from app.projects import service as project_svc

        user = user_svc.create_user(s, "rita", "reviewer", "rita-e2e-password")
        rita = Account("rita", "rita-e2e-password", user_svc.create_token(s, user, "e2e"))
        project = s.query(Project).one()
        project_svc.add_member(s, project, user)
        pid = project.id
    engine.dispose()
    url, server = start_live_server(data)
    try:
        site = Site(url=url, alice=accounts["alice"], bob=accounts["bob"], frames=frames,
                    cell_size=cell_size)
        for acc in (*accounts.values(), rita):
            site.storage[acc.name] = _log_in(chromium, url, acc)
        yield site, rita, pid
    finally:
        stop(server)


def _paint(ann: Annotator, strokes) -> None:
    for key, a, b in strokes:
        ann.key(key)
        ann.drag(a, b)
    ann.wait_saved()


def _consensus_cells(site: Site, rita: Account, pid: int, query: str = "") -> np.ndarray:
    with site.api(rita) as api:
        r = api.get(f"/api/projects/{pid}/export/masks.zip?consensus=true{query}")
        r.raise_for_status()
    zf = zipfile.ZipFile(io.BytesIO(r.content))
    name = sorted(n for n in zf.namelist() if n.startswith("masks/"))[0]
    mask = cv2.imdecode(np.frombuffer(zf.read(name), np.uint8), cv2.IMREAD_UNCHANGED)
    s = site.cell_size
    return mask[s // 2::s, s // 2::s]


def test_label_report_adjudicate_export(agree_site, chromium, tmp_path):
    site, rita, pid = agree_site
    EVIDENCE.mkdir(parents=True, exist_ok=True)
    errors: list[str] = []

    def context(who, size=(1280, 900)):
        ctx = chromium.new_context(base_url=site.url, storage_state=site.storage[who],
                                   viewport={"width": size[0], "height": size[1]})
        ctx.set_default_timeout(15_000)
        return ctx

    # -- two annotators label overlapping cells of frame 0 (and a few of frame 1)
    for who, strokes0, strokes1 in (
        ("alice", [("1", (0, 0), (0, 11)), ("4", (1, 0), (1, 5)), ("2", (5, 0), (5, 11))],
         [("2", (5, 0), (5, 11))]),
        ("bob", [("1", (0, 0), (0, 5)), ("2", (0, 6), (0, 11)), ("4", (1, 0), (1, 2)),
                 ("1", (1, 3), (1, 5)), ("2", (5, 0), (5, 11))],
         [("2", (5, 0), (5, 8)), ("1", (5, 9), (5, 11))]),
    ):
        ctx = context(who)
        page = ctx.new_page()
        page.on("pageerror", lambda e: errors.append(str(e)))
        acc = site.alice if who == "alice" else site.bob
        ann = Annotator(page, site, acc)
        ann.open(0)
        _paint(ann, strokes0)
        ann.open(1)
        _paint(ann, strokes1)
        ctx.close()

    # -- the library on the exported CSV
    with site.api(rita) as api:
        csv_text = api.get(f"/api/projects/{pid}/export.csv").raise_for_status().text
    (tmp_path / "export.csv").write_text(csv_text)
    ref = agreement_report(read_export_csv(tmp_path / "export.csv"), n_boot=200, seed=0).to_dict()
    [pair] = ref["cohen_kappa"]
    assert (pair["a"], pair["b"], pair["n"]) == ("alice", "bob", 12 + 6 + 12 + 12)

    # -- the report page shows the same figures
    for w, h in SIZES:
        ctx = context("rita", (w, h))
        page = ctx.new_page()
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(f"/projects/{pid}/agreement")
        expect(page.get_by_test_id("cohen-value-alice-bob")).to_have_text(f"{pair['value']:.3f}")
        expect(page.get_by_test_id("stat-fleiss_kappa-value")).to_have_text(
            f"{ref['fleiss_kappa']['value']:.3f}")
        expect(page.get_by_test_id("stat-krippendorff_alpha-value")).to_have_text(
            f"{ref['krippendorff_alpha']['value']:.3f}")
        heat = page.get_by_test_id("kappa-heatmap")
        expect(heat).to_be_visible()
        expect(heat.locator('[data-testid^="heatmap-cell-"]')).to_have_count(1)
        expect(heat.locator('[data-testid^="heatmap-cell-"] rect')).to_have_count(1)
        assert float(heat.get_by_test_id("heatmap-cell-alice-bob").get_attribute("data-value")) \
            == pytest.approx(pair["value"], abs=1e-12)
        expect(page.get_by_test_id("cellmap")).to_have_attribute("data-ready", "true")
        page.screenshot(path=str(EVIDENCE / f"report-{w}x{h}.png"), full_page=True)
        ctx.close()

    # -- clicking a frame in the strip opens its adjudication view
    ctx = context("rita", SIZES[1])
    page = ctx.new_page()
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(f"/projects/{pid}/agreement")
    f0 = site.frames[0]
    page.get_by_test_id(f"strip-frame-{f0.id}").click()
    page.wait_for_url(f"**/frames/{f0.id}/adjudicate")
    root = page.get_by_test_id("adjudicate")
    expect(root).to_have_attribute("data-ready", "true")
    expect(page.get_by_test_id("mini-alice")).to_be_visible()
    expect(page.get_by_test_id("mini-bob")).to_be_visible()
    expect(page.get_by_test_id("mini-consensus")).to_be_visible()
    before = _consensus_cells(site, rita, pid)
    # overlap 2: the consensus needs 2 votes by default, so split cells are undecided ...
    assert before[0, 0] == 0 and before[0, 6] == 255 and before[1, 4] == 255
    # ... and with 1 vote, the paper's tie rule: wall (alice) vs floor (bob) gives the lower
    # code, wall vs object gives object
    one = _consensus_cells(site, rita, pid, "&min_votes=1")
    assert one[0, 6] == 0 and one[1, 4] == 3
    gold = page.locator("#gold-stage")
    page.get_by_test_id("brush-annotator-bob").click()
    gold.get_by_test_id("cell-0-6").click()
    page.get_by_test_id("brush-wall").click()
    gold.get_by_test_id("cell-1-4").click()
    expect(root).to_have_attribute("data-pending", "2")
    expect(gold.get_by_test_id("cell-0-6")).to_have_attribute("data-label", "floor")
    page.screenshot(path=str(EVIDENCE / "adjudicate-1920x1080.png"), full_page=True)
    page.get_by_test_id("gold-save").click()
    expect(page.get_by_test_id("gold-state")).to_have_attribute("data-state", "saved")
    expect(root).to_have_attribute("data-pending", "0")
    after = _consensus_cells(site, rita, pid)
    assert after[0, 6] == 1 and after[1, 4] == 0  # gold wins in the consensus export
    assert np.argwhere(after != before).tolist() == [[0, 6], [1, 4]]
    one_after = _consensus_cells(site, rita, pid, "&min_votes=1")
    assert np.argwhere(one_after != one).tolist() == [[0, 6], [1, 4]]
    with site.api(rita) as api:
        g = api.get(f"/api/frames/{f0.id}/gold").raise_for_status().json()
    assert {(c["row"], c["col"], c["label"], c["decided_by"]) for c in g["cells"]} == \
        {(0, 6, "floor", "rita"), (1, 4, "wall", "rita")}
    ctx.close()
    ctx = context("rita", SIZES[0])
    page = ctx.new_page()
    page.goto(f"/frames/{f0.id}/adjudicate")
    expect(page.get_by_test_id("adjudicate")).to_have_attribute("data-ready", "true")
    page.screenshot(path=str(EVIDENCE / "adjudicate-1366x768.png"), full_page=True)
    page.goto(f"/projects/{pid}/adjudication")
    expect(page.get_by_test_id("queue-table")).to_be_visible()
    page.screenshot(path=str(EVIDENCE / "queue-1366x768.png"), full_page=True)
    ctx.close()
    # annotators never see the report
    with httpx.Client(base_url=site.url, headers={"Authorization": f"Bearer {site.alice.token}"}) as c:
        assert c.get(f"/api/projects/{pid}/agreement").status_code == 404
    assert not errors, errors
