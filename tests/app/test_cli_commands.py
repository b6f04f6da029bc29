"""The app's CLI (in-process through ``monoobs.cli.main``): db, users, tokens, projects, import/export."""

from __future__ import annotations

import io

import cv2
import numpy as np
import pytest

from monoobs.cli import main
from tests.support import require


@pytest.fixture
def data(tmp_path):
    return tmp_path / "data"


def run(capsys, *argv, stdin: str | None = None, monkeypatch=None) -> tuple[int, str, str]:
    if stdin is not None:
        monkeypatch.setattr("sys.stdin", io.StringIO(stdin))
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_db_upgrade_user_add_and_token(data, capsys, monkeypatch):
    rc, out, _ = run(capsys, "db", "upgrade", "--data", str(data))
    assert rc == 0 and (data / "monoobs.sqlite3").is_file()
    rc, out, _ = run(capsys, "user", "add", "alice", "--role", "admin", "--password-stdin",
                     "--data", str(data), stdin="alice-password\n", monkeypatch=monkeypatch)
    assert rc == 0 and "password" not in out
    rc, out, _ = run(capsys, "user", "add", "bob", "--role", "annotator", "--data", str(data))
    assert rc == 0
    generated = out.split("password (shown once): ")[1].strip()
    rc, out, _ = run(capsys, "token", "create", "alice", "--data", str(data))
    token = out.strip()
    assert rc == 0 and token.startswith("mo_")

    from fastapi.testclient import TestClient

    from app.config import Settings
    from app.main import create_app

    app = create_app(Settings(data_dir=data), migrate=False)
    with TestClient(app) as c:
        me = c.get("/api/me", headers={"Authorization": f"Bearer {token}"}).json()
        assert (me["name"], me["role"]) == ("alice", "admin")
        from app.users import service as users

        with app.state.session_factory() as s:
            assert users.authenticate(s, "bob", generated) is not None
            assert users.authenticate(s, "alice", "alice-password") is not None
    app.state.engine.dispose()


@pytest.mark.parametrize("argv, fragment", [
    (["user", "add", "x y", "--role", "admin"], "user name"),
    (["token", "create", "nobody"], "no user named"),
    (["project", "add-member", "nope", "alice"], "no project named"),
])
def test_cli_errors_are_one_line_exit_2(data, capsys, argv, fragment):
    rc, _, err = run(capsys, *argv, "--data", str(data))
    assert rc == 2 and fragment in err and err.count("\n") == 1


def test_short_password_on_stdin_is_refused(data, capsys, monkeypatch):
    rc, _, err = run(capsys, "user", "add", "carol", "--role", "reviewer", "--password-stdin",
                     "--data", str(data), stdin="short\n", monkeypatch=monkeypatch)
    assert rc == 2 and "at least 8" in err


def test_import_labelled_set_and_export_masks(data, capsys, tmp_path):
    """A real labelled set (../shared/data/nyuv2-test-4) enters as an annotator's labels, and
    comes out again as masks that give the same cell labels."""
    from tests.conftest import DATA

    src = DATA / "nyuv2-test-4"
    require(src.is_dir(), f"{src} is missing")
    from monoobs.grid import mask_to_cell_labels
    from monoobs.video import list_images

    assert run(capsys, "project", "create", "nyu", "--data", str(data))[0] == 0
    rc, out, err = run(capsys, "project", "import-set", "nyu", str(src), "--annotator", "nyu-gt",
                       "--data", str(data))
    assert rc == 0, err
    out_dir = tmp_path / "export"
    rc, out, err = run(capsys, "project", "export-masks", "nyu", str(out_dir), "--annotator",
                       "nyu-gt", "--data", str(data))
    assert rc == 0, err
    stems = [p.stem for p in list_images(src / "images")]
    exported = sorted(out_dir.glob("masks/*.png"))
    assert len(exported) == len(stems)
    for stem in stems:
        want = mask_to_cell_labels(cv2.imread(str(src / "masks" / f"{stem}.png"),
                                              cv2.IMREAD_UNCHANGED))
        got_mask = cv2.imread(str(out_dir / "masks" / f"v0001_{stem}.png"), cv2.IMREAD_UNCHANGED)
        src_mask = cv2.imread(str(src / "masks" / f"{stem}.png"), cv2.IMREAD_UNCHANGED)
        assert got_mask.shape == src_mask.shape
        got = mask_to_cell_labels(got_mask)
        assert np.array_equal(got, want), stem
        assert (out_dir / "images" / f"v0001_{stem}.png").is_file()
    # consensus of one annotator is that annotator
    rc, *_ = run(capsys, "project", "export-masks", "nyu", str(tmp_path / "cons"), "--consensus",
                 "--data", str(data))
    assert rc == 0 and len(list((tmp_path / "cons" / "masks").glob("*.png"))) == len(stems)


def test_exported_set_is_readable_by_the_library(data, capsys, tmp_path):
    """What annotators made can be read by monoobs.dataset (what ``monoobs train`` reads)."""
    from tests.conftest import DATA

    src = DATA / "nyuv2-test-4"
    require(src.is_dir(), f"{src} is missing")
    dataset = pytest.importorskip("monoobs.dataset")
    run(capsys, "project", "create", "nyu", "--data", str(data))
    run(capsys, "project", "import-set", "nyu", str(src), "--annotator", "gt", "--data", str(data))
    run(capsys, "project", "export-masks", "nyu", str(tmp_path / "set"), "--annotator", "gt",
        "--data", str(data))
    reader = getattr(dataset, "read_labelled_set", None)
    require(reader is not None, "monoobs.dataset.read_labelled_set is not there")
    items = reader(tmp_path / "set")
    assert len(list(items)) == 4
