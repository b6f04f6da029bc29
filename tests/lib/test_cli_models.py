"""monoobs train / predict / evaluate / experiment on small synthetic sets, end to end."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from monoobs.cli import main
from monoobs.video import VideoReader


@pytest.fixture(scope="module")
def sets(tmp_path_factory):
    from monoobs import synth

    root = tmp_path_factory.mktemp("sets")
    synth.generate(root / "a", frames=41, seed=3, size=(320, 240), every=5)
    synth.generate(root / "b", frames=41, seed=4, size=(320, 240), every=10, scene="room")
    return root


@pytest.fixture(scope="module")
def model(sets):
    out = sets / "m.model"
    assert main(["train", str(sets / "a"), "--features", "hog,entropy,flow", "--out", str(out),
                 "--quiet"]) == 0
    return out


def test_train_predict_with_overlay(model, sets, tmp_path, capsys):
    csv = tmp_path / "p.csv"
    mp4 = tmp_path / "o.mp4"
    assert main(["predict", str(model), str(sets / "b" / "video.mp4"), "--every", "20",
                 "--out", str(csv), "--overlay", str(mp4), "--quiet"]) == 0
    lines = csv.read_text().splitlines()
    assert lines[0] == "frame,row,col,label,name,score_wall,score_object"
    assert len(lines) == 1 + 3 * 12  # frames 0, 20, 40 of 4x3 cells
    assert {ln.split(",")[4] for ln in lines[1:]} <= {"wall", "object", "unknown"}
    r = VideoReader(mp4, count_frames=True)
    assert r.info.frame_count == 3 and (r.info.width, r.info.height) == (320, 240)
    # overlay: white = wall, red = object, blended over the frame
    frames = [f.image for f in VideoReader(mp4, color=True).frames()]
    first = [ln.split(",") for ln in lines[1:13]]
    obj = [(int(r_), int(c)) for _, r_, c, _, name, *_ in first if name == "object"]
    if obj:
        r0, c0 = obj[0]
        px = frames[0][r0 * 80 + 40, c0 * 80 + 40].astype(int)
        assert px[0] > px[1] + 40 and px[0] > px[2] + 40


def test_predict_smooth_and_dask(model, sets, tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    video = str(sets / "b" / "video.mp4")
    assert main(["predict", str(model), video, "--every", "10", "--out", str(a), "--quiet"]) == 0
    assert main(["predict", str(model), video, "--every", "10", "--out", str(b), "--quiet",
                 "--dask", "local", "--workers", "2"]) == 0
    assert a.read_text() == b.read_text()
    s = tmp_path / "s.csv"
    assert main(["predict", str(model), video, "--every", "10", "--out", str(s), "--smooth",
                 "--quiet"]) == 0
    assert len(s.read_text().splitlines()) == len(a.read_text().splitlines())


def test_evaluate_json(model, sets, capsys):
    capsys.readouterr()
    assert main(["evaluate", str(model), str(sets / "b"), "--json", "--every", "10"]) == 0
    obj = json.loads(capsys.readouterr().out)
    for key in ("misclassification_pct", "majority_baseline_pct", "object_recall", "unknown_pct"):
        assert key in obj
    assert obj["majority_baseline_of"] == "training"  # the model file holds its label counts
    assert 0 <= obj["misclassification_pct"] <= 100
    assert obj["sets"][0]["set"] == "b" and obj["sets"][0]["n"] == 5 * 12


def test_evaluate_report(model, sets, tmp_path):
    rep = tmp_path / "rep"
    assert main(["evaluate", str(model), str(sets / "b"), "--report", str(rep), "--quiet",
                 "--every", "20"]) == 0
    md = (rep / "report.md").read_text()
    for png in ("confusion_m.png", "per_frame_error.png", "contact_sheet.png"):
        assert (rep / png).is_file() and png in md
    # scored: frames 0, 20, 40 of the labelled 0, 10, ..., 40; the sheet shows those
    report = json.loads((rep / "report.json").read_text())
    scored = {r["frame"] for r in report["per_frame"]["b"]["m"]}
    assert len(scored) == 3
    sheet = cv2.imread(str(rep / "contact_sheet.png"))
    assert sheet is not None and sheet.shape[0] > 100 and sheet.std() > 10


def test_scored_overlays_paint_the_predictions(sets):
    """The overlay of a frame is the frame with wall cells blended white and object cells red,
    where the predictions say so (here: the true labels as predictions, so nothing is wrong)."""
    from monoobs.dataset import read_labelled_set
    from monoobs.extract import FeatureExtractor
    from monoobs.labels import OBJECT, WALL
    from monoobs.training import cell_table, scored_overlays

    ls = read_labelled_set(sets / "b")
    table = cell_table([ls], FeatureExtractor(["entropy"]))
    images, captions = scored_overlays([ls], table, table.y, every=1, max_frames=2)
    assert len(images) == 2 and all("0/" in c for c in captions)
    first = next(iter(ls))
    frame = first.image(color=True).astype(float)
    over = images[0].astype(float)
    labels = first.cell_labels()
    r, c = np.argwhere(labels == OBJECT)[0]
    cell = np.s_[r * 80:(r + 1) * 80, c * 80:(c + 1) * 80]
    assert (over[cell][..., 0] - frame[cell][..., 0]).mean() > 10   # redder
    r, c = np.argwhere(labels == WALL)[0]
    cell = np.s_[r * 80:(r + 1) * 80, c * 80:(c + 1) * 80]
    assert (over[cell] - frame[cell]).mean() > 5  # whiter


def test_bad_model_and_bad_set_exit_1_bad_arguments_2(model, sets, tmp_path, capsys):
    junk = tmp_path / "junk.model"
    junk.write_bytes(b"not a model at all")
    capsys.readouterr()
    assert main(["predict", str(junk), str(sets / "b" / "video.mp4"), "--out",
                 str(tmp_path / "x.csv")]) == 1
    err = capsys.readouterr().err.strip()
    assert "junk.model" in err and "\n" not in err
    assert not (tmp_path / "x.csv").exists()
    assert main(["evaluate", str(model), str(tmp_path)]) == 1
    assert "not a labelled set" in capsys.readouterr().err
    assert main(["train", str(tmp_path / "nope"), "--out", str(tmp_path / "m")]) == 1
    assert main(["train", str(sets / "a"), "--features", "sift", "--out", str(tmp_path / "m")]) == 2
    assert not (tmp_path / "m").exists()


def test_model_with_another_feature_layout_is_refused(model, tmp_path, capsys):
    from monoobs.classify import read_model_header
    from monoobs.training import load_cell_model

    header = read_model_header(model)
    assert header["metadata"]["features"] == ["hog", "entropy", "flow"]
    m = load_cell_model(model)
    ext = m.named_steps["features"]
    # simulate a model from a monoobs whose HOG had another width
    ext.widths_["hog"] += 1
    from monoobs.classify import ModelError, save_model

    bad = tmp_path / "bad.model"
    save_model(m, bad, feature_names=[f"x{i}" for i in range(ext.n_features_out_ + 1)])
    with pytest.raises(ModelError, match="feature layout differs"):
        load_cell_model(bad)


def test_model_with_the_same_width_but_other_columns_is_refused(model, tmp_path, capsys):
    """A model whose header names the same number of columns in another order (or others)
    computes features this monoobs would put elsewhere: refused, exit 1, one line."""
    from monoobs.classify import ModelError, save_model
    from monoobs.training import load_cell_model

    m = load_cell_model(model)
    names = list(m.model_header_["feature_names"])
    bad = tmp_path / "shuffled.model"
    save_model(m, bad, feature_names=names[::-1])
    with pytest.raises(ModelError, match="column 0 is"):
        load_cell_model(bad)
    capsys.readouterr()
    assert main(["evaluate", str(bad), str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip()
    assert "feature layout differs" in err and "\n" not in err


def test_predict_outputs_are_all_or_nothing(model, sets, tmp_path, capsys, monkeypatch):
    video = str(sets / "b" / "video.mp4")
    # an output that is a folder: refused before any work, one line, exit 2
    capsys.readouterr()
    assert main(["predict", str(model), video, "--out", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "is a folder" in err and "\n" not in err
    # the overlay writer fails half-way: neither the CSV nor a partial video is left
    import monoobs.video
    from monoobs.video import VideoError

    def failing_writer(path, frames, *, fps=25.0):
        Path(path).write_bytes(b"partial")
        raise VideoError(f"{path}: disk full")

    csv, mp4 = tmp_path / "p.csv", tmp_path / "o.mp4"
    monkeypatch.setattr(monoobs.video, "write_video", failing_writer)
    assert main(["predict", str(model), video, "--out", str(csv), "--overlay", str(mp4),
                 "--every", "20", "--quiet"]) == 2
    assert "cannot write a video" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # no CSV, no video, no temporary files
    monkeypatch.undo()
    assert main(["predict", str(model), video, "--out", str(csv), "--overlay", str(mp4),
                 "--every", "20", "--quiet"]) == 0
    assert csv.is_file() and mp4.is_file()
    mp4.unlink()
    mp4.mkdir()  # an overlay target that is a folder: refused before any work
    csv.unlink()
    assert main(["predict", str(model), video, "--out", str(csv), "--overlay", str(mp4),
                 "--quiet"]) == 2
    assert not csv.exists()
    assert main(["predict", str(model), video, "--out", str(csv), "--overlay", str(csv),
                 "--quiet"]) == 2
    for bad in ("0", "-3", "two"):
        with pytest.raises(SystemExit) as exc:
            main(["predict", str(model), video, "--out", str(csv), "--workers", bad])
        assert exc.value.code == 2
    assert not csv.exists()


def test_evaluate_errors_are_one_line(model, sets, tmp_path, capsys):
    import shutil

    # a set whose masks are all unlabelled: nothing to score
    empty = tmp_path / "empty"
    shutil.copytree(sets / "b", empty)
    for m in (empty / "masks").iterdir():
        cv2.imwrite(str(m), np.full(cv2.imread(str(m), cv2.IMREAD_UNCHANGED).shape, 255, np.uint8))
    for extra in ([], ["--json"]):
        capsys.readouterr()
        assert main(["evaluate", str(model), str(empty), "--quiet", *extra]) == 1
        err = capsys.readouterr().err.strip()
        assert "no labelled cells" in err and "\n" not in err
    # --report naming an existing file
    taken = tmp_path / "taken"
    taken.write_text("x")
    assert main(["evaluate", str(model), str(sets / "b"), "--report", str(taken), "--quiet"]) == 2
    assert "is a file" in capsys.readouterr().err
    assert taken.read_text() == "x"
    # two sets of one name
    other = tmp_path / "other" / "b"
    shutil.copytree(sets / "b", other)
    assert main(["evaluate", str(model), str(sets / "b"), str(other), "--quiet"]) == 1
    assert "two sets are named 'b'" in capsys.readouterr().err


def test_experiment_tiny(tmp_path, capsys):
    out = tmp_path / "exp"
    assert main(["experiment", "--out", str(out), "--videos", "3", "--train", "2",
                 "--frames", "21", "--every", "10", "--train-every", "10", "--quiet"]) == 0
    res = json.loads((out / "results.json").read_text())
    exps = res["table"]["experiments"]
    assert exps[:4] == ["Brightness", "FD", "BSS", "All"]
    row = res["table"]["rows"][0]
    assert row["dataset"].startswith("test-3")
    for e in ("FD", "BSS", "All"):
        assert 0 <= row["results"][e]["misclassification_pct"] <= 100
    assert "| Dataset | Base% | Majority% |" in (out / "results.md").read_text()
    assert main(["experiment", "--out", str(out), "--videos", "2", "--train", "2"]) == 2
    assert np.isfinite(res["table"]["pooled"]["majority_baseline_pct"])


def test_train_with_context_features(sets, tmp_path, capsys):
    out = tmp_path / "ctx.model"
    assert main(["train", str(sets / "a"), "--features", "entropy,moments+context", "--out", str(out),
                 "--kernel", "rbf", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(out), str(sets / "b"), "--json", "--every", "10"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert obj["sets"][0]["n"] == 5 * 12
    csv = tmp_path / "c.csv"
    assert main(["predict", str(out), str(sets / "b" / "video.mp4"), "--every", "20", "--out",
                 str(csv), "--quiet"]) == 0
    assert len(csv.read_text().splitlines()) == 1 + 3 * 12


def test_train_boosting_then_predict_and_evaluate(sets, tmp_path, capsys):
    out = tmp_path / "boost.model"
    assert main(["train", str(sets / "a"), str(sets / "b"), "--features", "hog,texture,flow",
                 "--classifier", "boosting", "--search", "--out", str(out), "--quiet"]) == 0
    assert "boosted-tree models" in capsys.readouterr().out
    from monoobs.classify import BoostedCellClassifier, read_model_header
    from monoobs.training import load_cell_model

    clf = load_cell_model(out).named_steps["classifier"]
    assert isinstance(clf, BoostedCellClassifier)
    assert set(clf.search_results["best_params"]) == {"learning_rate", "max_leaf_nodes"}
    assert read_model_header(out)["estimator"].endswith("Pipeline")
    csv = tmp_path / "p.csv"
    assert main(["predict", str(out), str(sets / "b" / "video.mp4"), "--every", "20",
                 "--out", str(csv), "--smooth", "--quiet"]) == 0
    assert len(csv.read_text().splitlines()) == 1 + 3 * 12
    capsys.readouterr()
    assert main(["evaluate", str(out), str(sets / "b"), "--json", "--every", "10"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert 0 <= res["misclassification_pct"] <= 100


@pytest.mark.parametrize("value", ["x", "-1"])
def test_experiment_bad_building_exits_2(tmp_path, capsys, value):
    assert main(["experiment", "--out", str(tmp_path / "e"), "--building", value, "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--building" in err and "\n" not in err
    assert not (tmp_path / "e").exists()
