"""``monoobs agreement`` on an export CSV and on mask sets, against the reference packages."""

from __future__ import annotations

import csv
import json

import cv2
import krippendorff
import numpy as np
import pytest
from sklearn.metrics import cohen_kappa_score
from statsmodels.stats.inter_rater import aggregate_raters
from statsmodels.stats.inter_rater import fleiss_kappa as sm_fleiss

from monoobs.agreement.io import read_export_csv
from monoobs.cli import main
from monoobs.labels import collapse_wall_object
from tests.lib.agreement.sim import NAMES, by_item, simulate

TOL = 1e-9
COLUMNS = ["project", "video", "frame_index", "row", "col", "annotator", "label", "time"]


def _export(path, sim):
    with path.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(COLUMNS)
        for v, f, r, c, a, lab in sim.records():
            w.writerow(["demo", v, f, r, c, a, NAMES[lab], "2026-12-16T12:00:00Z"])
    return path


@pytest.fixture(scope="module")
def sim4():
    """4 annotators, each frame given to 2-4 of them, every cell of a frame rated by each."""
    return simulate(n_frames=90, n_raters=4, per_frame=(2, 4), drop=0.0, seed=21)


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("classes", [4, 2])
def test_cli_json_gives_the_reference_values(tmp_path, capsys, sim4, classes):
    csv_path = _export(tmp_path / "export.csv", sim4)
    d = _json(capsys, ["agreement", str(csv_path), "--json", "--classes", str(classes),
                       "--bootstrap", "100"])
    items = by_item(sim4)
    assert {len(v) for v in items.values()} == {2, 3, 4}
    conv = (lambda x: int(collapse_wall_object(np.asarray([x]))[0])) if classes == 2 else int
    assert d["n_items"] == len(items)
    assert d["annotators"] == ["ann0", "ann1", "ann2", "ann3"]
    # Cohen: sklearn on the cells each pair rated
    assert len(d["cohen_kappa"]) == 6
    for p in d["cohen_kappa"]:
        common = [(conv(v[p["a"]]), conv(v[p["b"]])) for v in items.values()
                  if p["a"] in v and p["b"] in v]
        assert p["n"] == len(common)
        assert abs(p["value"] - cohen_kappa_score(*zip(*common, strict=True))) < TOL
        lo, hi = p["ci95"]
        assert lo < p["value"] < hi
    # Fleiss: statsmodels on the cells with the modal count
    fk = d["fleiss_kappa"]
    m = fk["raters_per_item"]
    rows = [[conv(x) for x in v.values()] for v in items.values() if len(v) == m]
    table, _ = aggregate_raters(np.asarray(rows))
    assert fk["n_items"] == len(rows)
    assert abs(fk["value"] - sm_fleiss(table, method="fleiss")) < TOL
    assert f"exactly {m} annotators" in fk["cells"]
    # alpha: the krippendorff package on every cell
    keys = list(items)
    data = np.full((4, len(keys)), np.nan)
    for u, k in enumerate(keys):
        for a, lab in items[k].items():
            data[int(a[-1]), u] = conv(lab)
    ka = d["krippendorff_alpha"]
    assert abs(ka["value"] - krippendorff.alpha(reliability_data=data,
                                                level_of_measurement="nominal")) < TOL
    assert ka["n_items"] == len(keys) and len(ka["ci95"]) == 2
    assert len(d["per_class"]) == classes
    assert d["consensus"]["n_items"] == len(keys)
    assert d["consensus"]["dawid_skene"]["converged"]


def test_cli_text_and_report(tmp_path, capsys, sim4):
    csv_path = _export(tmp_path / "export.csv", sim4)
    out = tmp_path / "report"
    assert main(["agreement", str(csv_path), "--report", str(out), "--bootstrap", "50"]) == 0
    text = capsys.readouterr().out
    assert "Fleiss' kappa" in text and "Cohen ann0-ann1" in text
    for name in ("summary.csv", "cohen_kappa.csv", "cohen_matrix.csv", "confusion.csv",
                 "per_class.csv", "per_annotator.csv", "per_frame.csv", "dawid_skene.csv"):
        assert (out / name).is_file(), name
    with (out / "cohen_kappa.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6 and {r["a"] for r in rows} == {"ann0", "ann1", "ann2"}
    with (out / "per_frame.csv").open() as fh:
        assert len(list(csv.DictReader(fh))) == 90
    img = cv2.imread(str(out / "kappa_heatmap.png"))
    assert img is not None and img.shape[0] > 200 and img.std() > 10
    assert cv2.imread(str(out / "dawid_skene_confusion.png")) is not None


def test_cli_same_seed_same_json(tmp_path, capsys, sim4):
    csv_path = _export(tmp_path / "export.csv", sim4)
    argv = ["agreement", str(csv_path), "--json", "--bootstrap", "30", "--seed", "5"]
    assert _json(capsys, argv) == _json(capsys, argv)


def test_cli_on_mask_sets(tmp_path, capsys):
    """Three annotators' mask sets (folder name = annotator) of the same 2 stems plus one
    stem only two annotators have."""
    rng = np.random.default_rng(0)
    base = rng.integers(0, 4, size=(6, 8)).astype(np.uint8)
    sets = []
    for name, flips in (("alice", 0), ("bob", 5), ("carol", 12)):
        root = tmp_path / name / "masks"
        root.mkdir(parents=True)
        for stem in ("f1", "f2") + (("f3",) if name != "carol" else ()):
            cells = base.copy()
            idx = rng.choice(48, size=flips, replace=False)
            cells.flat[idx] = (cells.flat[idx] + 1) % 4
            mask = np.kron(cells, np.ones((80, 80), np.uint8))
            mask[:80, :80] = 255  # one cell unlabelled
            cv2.imwrite(str(root / f"{stem}.png"), mask)
        sets.append(str(tmp_path / name))
    d = _json(capsys, ["agreement", *sets, "--json", "--bootstrap", "20"])
    assert d["annotators"] == ["alice", "bob", "carol"]
    assert d["n_items"] == 3 * 47
    assert d["raters_per_item"] == {"2": 47, "3": 94}
    ab = next(p for p in d["cohen_kappa"] if (p["a"], p["b"]) == ("alice", "bob"))
    assert ab["n"] == 3 * 47


@pytest.mark.parametrize(("content", "message"), [
    ("", "empty file"),
    ("project,video,frame_index,row,col,annotator,time\np,1,0,0,0,a,t\n", "missing column(s) label"),
    ("project,video,frame_index,row,col,annotator,label,time\n", "no ratings"),
    ("project,video,frame_index,row,col,annotator,label,time\np,1,0,0,0,a,sky,t\n",
     "line 2: unknown label 'sky'"),
    ("project,video,frame_index,row,col,annotator,label,time\np,1,x,0,0,a,wall,t\n",
     "line 2: frame_index x is not an integer"),
    ("project,video,frame_index,row,col,annotator,label,time\np,1,0,0,0,a,wall,t\n"
     "p,1,0,0,0,a,floor,t\n", "rated cell"),
])
def test_cli_bad_input_exits_2_with_one_line(tmp_path, capsys, content, message):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    assert main(["agreement", str(path), "--json"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("monoobs: error: ")
    assert message in err


def test_cli_bad_arguments(tmp_path, capsys):
    assert main(["agreement", str(tmp_path / "nope.csv")]) == 2
    assert "no such file" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["agreement", str(tmp_path / "empty")]) == 2
    assert "not a mask set" in capsys.readouterr().err
    f = tmp_path / "x.csv"
    f.write_text("video,frame_index,row,col,annotator,label\n1,0,0,0,a,wall\n")
    assert main(["agreement", str(f), "--bootstrap", "-1"]) == 2
    assert "--bootstrap must be >= 0" in capsys.readouterr().err


def test_read_export_csv_of_two_projects(tmp_path):
    path = tmp_path / "e.csv"
    path.write_text("project,video,frame_index,row,col,annotator,label,time\n"
                    "p,1,0,0,0,a,wall,t\nq,1,0,0,0,a,Wall,t\n")
    r = read_export_csv(path)
    assert r.n_items == 2 and sorted(r.item_video.tolist()) == ["p/1", "q/1"]


def test_cli_gold_overrides_the_consensus(tmp_path, capsys):
    path = tmp_path / "e.csv"
    path.write_text("project,video,frame_index,row,col,annotator,label,time\n"
                    "p,1,0,0,0,a,wall,t\np,1,0,0,0,b,wall,t\np,1,0,0,1,a,floor,t\n"
                    "p,1,0,0,1,b,object,t\n")
    gold = tmp_path / "gold.csv"
    gold.write_text("video,frame_index,row,col,label,decided_by\n1,0,0,0,ceiling,rev\n")
    d = _json(capsys, ["agreement", str(path), "--json", "--gold", str(gold),
                       "--bootstrap", "0"])
    assert d["consensus"]["n_gold"] == 1
    assert d["consensus"]["labels"] == {"wall": 0, "floor": 0, "ceiling": 1, "object": 1}
    gold.write_text("video,frame_index,row,col,label\n1,0,0,0,sky\n")
    assert main(["agreement", str(path), "--gold", str(gold)]) == 2
    assert "line 2: unknown label 'sky'" in capsys.readouterr().err


def test_cli_on_real_masks(tmp_path, capsys, data_dir):
    """The NYUv2 test masks as one annotator ("gt", read in place) and two re-labellings
    written here: one that dilates the object region by 40 px, one that calls every floor
    pixel wall.  Checked against sklearn on the cell labels made by mask_to_cell_labels."""
    from monoobs.grid import mask_to_cell_labels

    src = data_dir / "nyuv2-test-4"
    masks = sorted((src / "masks").glob("*.png"))
    variants = {"dilated": lambda m: np.where(
        cv2.dilate((m == 3).astype(np.uint8), np.ones((81, 81), np.uint8)) > 0, 3, m),
        "nofloor": lambda m: np.where(m == 1, 0, m)}
    cells = {"gt": [], "dilated": [], "nofloor": []}
    for name, fn in variants.items():
        (tmp_path / name / "masks").mkdir(parents=True)
        for p in masks:
            m = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
            out = fn(m).astype(np.uint8)
            cv2.imwrite(str(tmp_path / name / "masks" / p.name), out)
            cells[name].append(mask_to_cell_labels(out))
    for p in masks:
        cells["gt"].append(mask_to_cell_labels(cv2.imread(str(p), cv2.IMREAD_UNCHANGED)))
    d = _json(capsys, ["agreement", str(src), str(tmp_path / "dilated"),
                       str(tmp_path / "nofloor"), "--json", "--bootstrap", "50"])
    assert d["annotators"] == ["dilated", "nofloor", "nyuv2-test-4"]
    assert d["n_frames"] == 4
    names = {"nyuv2-test-4": "gt", "dilated": "dilated", "nofloor": "nofloor"}
    for p in d["cohen_kappa"]:
        a, b = (np.stack(cells[names[x]]).ravel() for x in (p["a"], p["b"]))
        both = (a != 255) & (b != 255)
        assert p["n"] == int(both.sum())
        assert abs(p["value"] - cohen_kappa_score(a[both], b[both])) < TOL
    dil = next(p for p in d["cohen_kappa"] if p["a"] == "dilated" and p["b"] == "nyuv2-test-4")
    assert dil["value"] < 1.0 and dil["confusion"][0][3] == 0  # dilation only adds objects
