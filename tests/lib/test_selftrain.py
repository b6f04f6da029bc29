"""Self-training (issue 16): the pseudo-label choice by hand, the second fit reproduced step by
step, the unlabelled video table from a real video, and ``monoobs train --unlabelled``."""

import numpy as np
import pytest
from sklearn.base import clone

from monoobs.classify import BoostedCellClassifier, read_model_header
from monoobs.cli import main
from monoobs.dataset import read_labelled_set
from monoobs.extract import FeatureExtractor
from monoobs.labels import OBJECT, UNLABELLED, WALL
from monoobs.selftrain import pseudo_label_weights, select_pseudo_labels, steady_cells
from monoobs.training import (
    CellTable,
    cell_table,
    domain_weights,
    table_features,
    train_model,
    unlabelled_video_rows,
    unlabelled_video_table,
)
from monoobs.video import VideoError

FEATS = ["brightness", "entropy", "hessian"]


def _cells(labels_by_frame: dict[int, list[int]], group: str = "v"):
    """Flat (labels, frames, rows, cols, groups) of a 1 x n grid per frame."""
    lab, fr, r, c = [], [], [], []
    for f, row in labels_by_frame.items():
        lab += row
        fr += [f] * len(row)
        r += [0] * len(row)
        c += list(range(len(row)))
    n = len(lab)
    return (np.array(lab), np.array(fr), np.array(r), np.array(c),
            np.full(n, group, dtype=object))


def test_steady_cells_by_hand():
    # cell 0 over frames 0, 5, 10, 15: 1 1 1 0 -> steady at frame 5 only (10 has next 0);
    # cell 1: 0 0 1 1 -> never (5: next is 1; 10: previous is 0); first and last frames never
    lab, fr, r, c, g = _cells({0: [1, 0], 5: [1, 0], 10: [1, 1], 15: [0, 1]})
    got = steady_cells(lab, fr, r, c, g)
    want = (fr == 5) & (c == 0)
    np.testing.assert_array_equal(got, want)
    # the row order does not matter, and a second video is judged on its own frames
    lab2, fr2, r2, c2, g2 = _cells({3: [3, 3], 4: [3, 3], 9: [3, 0]}, group="w")
    L, F, R, C, G = (np.concatenate(p) for p in zip((lab, fr, r, c, g),
                                                     (lab2, fr2, r2, c2, g2), strict=True))
    perm = np.random.default_rng(0).permutation(len(L))
    got = steady_cells(L[perm], F[perm], R[perm], C[perm], G[perm])
    want = ((G == "v") & (F == 5) & (C == 0)) | ((G == "w") & (F == 4) & (C == 0))
    np.testing.assert_array_equal(got, want[perm])
    # a video of two sampled frames has no steady cell; a cell missing next door is not steady
    assert not steady_cells(*_cells({0: [1], 1: [1]})).any()
    lab, fr, r, c, g = _cells({0: [1, 1], 1: [1, 1], 2: [1]})
    np.testing.assert_array_equal(steady_cells(lab, fr, r, c, g), (fr == 1) & (c == 0))


def test_select_pseudo_labels_by_hand():
    # 3 cells x 4 frames; margins (object > 0) keep their sign over time for cells 0 and 2,
    # cell 1 flips at frame 2: steady cells are frames 1 and 2 of cells 0 and 2 (4 cells)
    m = np.array([[2.0, -0.1, -3.0],
                  [1.0, -0.2, -4.0],
                  [5.0, 0.3, -0.5],
                  [1.0, 0.4, -1.0]])
    _, fr, r, c, g = _cells({f: [0, 0, 0] for f in range(4)})
    chosen, labels = select_pseudo_labels(m.reshape(-1), fr, r, c, g, fraction=0.5)
    np.testing.assert_array_equal(labels, np.where(m.reshape(-1) > 0, OBJECT, WALL))
    # steady |m|: 1.0, 4.0, 5.0, 0.5; the most confident half: 4.0 and 5.0
    want = np.zeros((4, 3), dtype=bool)
    want[1, 2] = want[2, 0] = True
    np.testing.assert_array_equal(chosen.reshape(4, 3), want)
    chosen_all, _ = select_pseudo_labels(m.reshape(-1), fr, r, c, g, fraction=1.0)
    assert chosen_all.sum() == 4
    with pytest.raises(ValueError, match="fraction"):
        select_pseudo_labels(m.reshape(-1), fr, r, c, g, fraction=0.0)
    with pytest.raises(ValueError, match="finite"):
        select_pseudo_labels(np.full(12, np.nan), fr, r, c, g, fraction=0.5)


def test_pseudo_label_weights_by_hand():
    # 250 chosen cells weighing half of 1,000 labelled video cells: 0.5 * 1000 / 250 = 2
    assert pseudo_label_weights(250, 1000.0, 0.5) == pytest.approx(2.0)
    with pytest.raises(ValueError, match="> 0"):
        pseudo_label_weights(250, 1000.0, 0.0)
    with pytest.raises(ValueError, match="no pseudo"):
        pseudo_label_weights(0, 1000.0, 0.5)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    from monoobs import synth

    root = tmp_path_factory.mktemp("selftrain_sets")
    synth.generate(root / "a", frames=41, seed=3, size=(320, 240), every=5)
    synth.generate(root / "b", frames=41, seed=4, size=(320, 240), every=10, scene="room")
    synth.generate(root / "u", frames=41, seed=6, size=(320, 240), every=4)
    return root


@pytest.fixture(scope="module")
def table(root):
    """Sets a and b labelled; set u's labels dropped: an unlabelled video set."""
    t = cell_table([read_labelled_set(root / n) for n in "abu"], FeatureExtractor(FEATS))
    y = np.where(t.groups == "u", UNLABELLED, t.y)
    return CellTable(t.raw, y, t.frames, t.rows, t.cols, t.groups, t.is_video,
                     t.object_fraction, t.background)


def test_self_training_is_the_documented_second_fit(table):
    tab = table
    assert tab.is_video == {"a": True, "b": True, "u": True}
    np.testing.assert_array_equal(unlabelled_video_rows(tab), tab.groups == "u")
    spec = {"fraction": 0.3, "weight": 0.5}
    clf = BoostedCellClassifier(max_iter=20)
    model = train_model(tab, features=FEATS, classifier=clone(clf), self_training=spec)
    got = model.named_steps["classifier"]
    info = got.search_results["self_training"]
    # by hand: the first fit on the labelled cells (PCA bases on every row), its margins on u
    ext = model.named_steps["features"]
    X = table_features(ext, tab)
    keep = tab.y != UNLABELLED
    first = clone(clf).fit(X[keep], tab.y[keep])
    u = np.flatnonzero(tab.groups == "u")
    m = first.object_margin(first.decision_function(X[u]))
    chosen, labels = select_pseudo_labels(m, tab.frames[u], tab.rows[u], tab.cols[u],
                                          tab.groups[u], fraction=0.3)
    assert info["pseudo_labelled"] == int(chosen.sum()) > 0
    assert info["unlabelled_cells"] == len(u) and info["videos"] == ["u"]
    assert info["pseudo_object_share"] == pytest.approx(np.mean(labels[chosen] == OBJECT))
    # the second fit: labelled cells weigh 1 (all video), the chosen ones 0.5 * n_labelled / k
    k = int(chosen.sum())
    w = np.concatenate([np.ones(int(keep.sum())), np.full(k, 0.5 * keep.sum() / k)])
    rows = np.concatenate([np.flatnonzero(keep), u[chosen]])
    second = clone(clf).fit(X[rows], np.concatenate([tab.y[keep], labels[chosen]]),
                            sample_weight=w)
    np.testing.assert_allclose(got.decision_function(X), second.decision_function(X))
    # it changes the model: the first fit's decisions differ
    assert not np.allclose(first.decision_function(X), got.decision_function(X))


def test_self_training_without_unlabelled_video_does_nothing(table):
    tab = table
    lab = tab.subset(tab.groups != "u")
    assert not unlabelled_video_rows(lab).any()
    clf = BoostedCellClassifier(max_iter=20)
    a = train_model(lab, features=FEATS, classifier=clone(clf),
                    self_training={"fraction": 0.3, "weight": 0.5})
    b = train_model(lab, features=FEATS, classifier=clone(clf))
    X = table_features(a.named_steps["features"], lab)
    np.testing.assert_array_equal(a.named_steps["classifier"].decision_function(X),
                                  b.named_steps["classifier"].decision_function(X))
    assert "self_training" not in (a.named_steps["classifier"].search_results or {})
    with pytest.raises(ValueError, match="wall_object"):
        train_model(tab, features=FEATS, classifier=BoostedCellClassifier(max_iter=5, mode="four"),
                    self_training={"fraction": 0.3, "weight": 0.5})
    with pytest.raises(ValueError, match="fraction and weight"):
        train_model(tab, features=FEATS, classifier=clone(clf), self_training={"share": 0.3})


def test_pseudo_cells_weigh_against_the_labelled_video_cells_when_stills_are_weighted(table):
    """With still_weight, stills are reweighted; the pseudo cells weigh ``weight`` times the
    labelled *video* cells (set b as stills here: a is the only labelled video)."""
    tab = table
    stills = CellTable(tab.raw, tab.y, tab.frames, tab.rows, tab.cols, tab.groups,
                       {"a": True, "b": False, "u": True}, tab.object_fraction, tab.background)
    clf = BoostedCellClassifier(max_iter=20)
    model = train_model(stills, features=FEATS, classifier=clone(clf), still_weight=1.0,
                        self_training={"fraction": 0.5, "weight": 1.0})
    X = table_features(model.named_steps["features"], stills)
    keep = stills.y != UNLABELLED
    w_lab = domain_weights(stills, 1.0)[keep]
    first = clone(clf).fit(X[keep], stills.y[keep], sample_weight=w_lab)
    u = np.flatnonzero(stills.groups == "u")
    m = first.object_margin(first.decision_function(X[u]))
    chosen, labels = select_pseudo_labels(m, stills.frames[u], stills.rows[u], stills.cols[u],
                                          stills.groups[u], fraction=0.5)
    k = int(chosen.sum())
    n_a = int(((stills.groups == "a") & keep).sum())
    w = np.concatenate([w_lab, np.full(k, 1.0 * n_a / k)])
    second = clone(clf).fit(X[np.concatenate([np.flatnonzero(keep), u[chosen]])],
                            np.concatenate([stills.y[keep], labels[chosen]]), sample_weight=w)
    np.testing.assert_allclose(model.named_steps["classifier"].decision_function(X),
                               second.decision_function(X))


def test_unlabelled_video_table_from_a_real_video(data_dir, tmp_path):
    video = data_dir / "sam2-bedroom-video" / "bedroom.mp4"
    ext = FeatureExtractor(["brightness", "flow"])
    t = unlabelled_video_table([video], ext, every=50)
    # 960 x 540: 12 x 6 full cells, frames 0, 50, 100, 150 of 200
    assert sorted(set(t.frames.tolist())) == [0, 50, 100, 150]
    assert len(t.y) == 4 * 72 and (t.y == UNLABELLED).all()
    assert set(t.groups.tolist()) == {"unlabelled:bedroom"}
    assert t.is_video == {"unlabelled:bedroom": True}
    assert t.rows.max() == 5 and t.cols.max() == 11
    # flow from the frame before each sampled one: frame 0 has none, the others do
    assert t.raw["flow"].shape[0] == len(t.y)
    np.testing.assert_array_equal(t.raw["brightness"][:72],
                                  ext.raw_blocks([(_first_frame(video), None)])["brightness"])
    assert not np.allclose(t.raw["flow"][:72], t.raw["flow"][72:144])
    with pytest.raises(VideoError):
        unlabelled_video_table([tmp_path / "missing.mp4"], ext)
    with pytest.raises(ValueError, match="distinct names"):
        unlabelled_video_table([video, video], ext)
    with pytest.raises(ValueError, match="every"):
        unlabelled_video_table([video], ext, every=0)


def _first_frame(video):
    from monoobs.video import VideoReader

    return next(VideoReader(video).frames()).image


def test_train_with_unlabelled_video_records_the_pseudo_labels(root, tmp_path, capsys,
                                                                monkeypatch, data_dir):
    from monoobs import training

    small = {**training.DEFAULT_RECIPE, "features": ",".join(FEATS),
             "normalise_families": ["hessian"],
             "clf": {**training.DEFAULT_RECIPE["clf"], "max_iter": 20}}
    monkeypatch.setattr(training, "DEFAULT_RECIPE", small)
    video = data_dir / "sam2-bedroom-video" / "bedroom.mp4"
    out = tmp_path / "d.model"
    assert main(["train", str(root / "a"), str(root / "b"), "--unlabelled", str(video),
                 "--unlabelled-every", "20", "--out", str(out), "--quiet"]) == 0
    assert "pseudo-labelled" in capsys.readouterr().out
    meta = read_model_header(out)["metadata"]
    assert meta["recipe"]["self_training"] == {"fraction": 0.3, "weight": 0.5}
    st = meta["search"]["self_training"]
    assert st["videos"] == ["unlabelled:bedroom"] and st["unlabelled_cells"] == 10 * 72
    assert 0 < st["pseudo_labelled"] <= 0.3 * 8 * 72 + 1  # frames 20..160 can be steady
    # the paper's scheme has no self-training step: refused, not ignored
    assert main(["train", str(root / "a"), "--paper", "--unlabelled", str(video),
                 "--out", str(out)]) == 2
    assert "--unlabelled" in capsys.readouterr().err
    # a missing video: a one-line error, no model file
    bad = tmp_path / "bad.model"
    assert main(["train", str(root / "a"), "--unlabelled", str(tmp_path / "none.mp4"),
                 "--out", str(bad), "--quiet"]) == 2
    assert not bad.exists()
