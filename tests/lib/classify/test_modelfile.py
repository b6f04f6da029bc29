"""Model files (monoobs.classify.modelfile): round trip, header, every refusal."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import FunctionTransformer

from monoobs.classify import (
    CellClassifier,
    ModelError,
    load_model,
    modelfile,
    read_model_header,
    save_model,
)
from monoobs.labels import OBJECT, WALL


def blobs(n=600, d=6, seed=0, sep=2.5, codes=(WALL, OBJECT)):
    """Gaussian blobs, one per label code, separated along the first axes."""
    rng = np.random.default_rng(seed)
    y = rng.choice(np.array(codes), size=n)
    centres = {c: sep * np.eye(d)[i % d] for i, c in enumerate(codes)}
    X = rng.normal(size=(n, d)) + np.stack([centres[c] for c in y])
    return X, y


# --- model files -------------------------------------------------------------------------------
NAMES = [f"hog_{i:03d}" for i in range(4)] + ["bss_000", "bss_001"]


@pytest.fixture(scope="module")
def fitted():
    X, y = blobs(200)
    return CellClassifier(kernel="rbf").fit(X, y), X


def test_save_load_round_trip(tmp_path, fitted):
    clf, X = fitted
    path = save_model(clf, tmp_path / "m.monoobs", metadata={"sets": ["obs3", "obs5"]},
                      feature_names=NAMES)
    header = read_model_header(path)
    assert header["format_version"] == modelfile.FORMAT_VERSION
    assert header["feature_names"] == NAMES and header["n_features"] == 6
    assert header["params"]["kernel"] == "rbf" and header["classes"] == [WALL, OBJECT]
    assert set(header["versions"]) >= {"numpy", "sklearn", "monoobs"}
    assert header["training"]["n_rows"] == 200
    assert header["metadata"] == {"sets": ["obs3", "obs5"]}
    json.dumps(header)
    back = load_model(path, expected_feature_names=NAMES)
    np.testing.assert_array_equal(back.decision_function(X), clf.decision_function(X))
    np.testing.assert_array_equal(back.predict(X), clf.predict(X))
    assert back.model_header_["metadata"]["sets"] == ["obs3", "obs5"]
    assert not (tmp_path / "m.monoobs.tmp").exists()


def test_save_rejects_wrong_number_of_names(tmp_path, fitted):
    with pytest.raises(ValueError, match="6 features"):
        save_model(fitted[0], tmp_path / "m", feature_names=NAMES[:3])


def _rewrite_header(path, **changes):
    data = path.read_bytes()
    rest = data[len(modelfile.MAGIC):]
    line, _, rest = rest.partition(b"\n")
    header = json.loads(rest[: int(line)])
    header.update(changes)
    head = json.dumps(header).encode()
    path.write_bytes(modelfile.MAGIC + str(len(head)).encode() + b"\n" + head + rest[int(line):])


def test_load_errors(tmp_path, fitted):
    clf, _ = fitted
    good = save_model(clf, tmp_path / "good", feature_names=NAMES)

    with pytest.raises(ModelError, match="no such model file"):
        load_model(tmp_path / "missing")

    junk = tmp_path / "junk.png"
    junk.write_bytes(b"\x89PNG\r\n\x1a\n not a model")
    with pytest.raises(ModelError, match="not a monoobs model file"):
        load_model(junk)

    plain = tmp_path / "plain.pkl"
    plain.write_bytes(pickle.dumps(clf))
    with pytest.raises(ModelError, match="not a monoobs model file"):
        load_model(plain)

    bad_len = tmp_path / "bad_len"
    bad_len.write_bytes(modelfile.MAGIC + b"99999\n{}")
    with pytest.raises(ModelError, match="bad header length"):
        load_model(bad_len)

    bad_json = tmp_path / "bad_json"
    bad_json.write_bytes(modelfile.MAGIC + b"5\n{nope")
    with pytest.raises(ModelError, match="not valid JSON"):
        load_model(bad_json)

    v2 = tmp_path / "v2"
    v2.write_bytes(good.read_bytes())
    _rewrite_header(v2, format_version=2)
    with pytest.raises(ModelError, match="format version 2 is not supported"):
        load_model(v2)

    corrupt = tmp_path / "corrupt"
    data = bytearray(good.read_bytes())
    data[-10] ^= 0xFF
    corrupt.write_bytes(bytes(data))
    with pytest.raises(ModelError, match="checksum"):
        load_model(corrupt)

    with pytest.raises(ModelError, match="model has 6 features, expected 5"):
        load_model(good, expected_feature_names=NAMES[:5])
    swapped = NAMES[:4] + ["bss_001", "bss_000"]
    with pytest.raises(ModelError, match="column 4: model has 'bss_000', expected 'bss_001'"):
        load_model(good, expected_feature_names=swapped)

    nameless = save_model(clf, tmp_path / "nameless")
    assert read_model_header(nameless)["feature_names"] is None
    with pytest.raises(ModelError, match="records no feature names"):
        load_model(nameless, expected_feature_names=NAMES)

    old = tmp_path / "old"
    old.write_bytes(good.read_bytes())
    versions = read_model_header(good)["versions"] | {"sklearn": "0.1"}
    _rewrite_header(old, versions=versions)
    with pytest.warns(UserWarning, match="scikit-learn 0.1"):
        load_model(old)

    assert issubclass(ModelError, ValueError)


def test_errors_are_one_line(tmp_path):
    junk = tmp_path / "junk"
    junk.write_text("hello\nworld\n")
    with pytest.raises(ModelError) as info:
        load_model(junk)
    assert "\n" not in str(info.value) and str(junk) in str(info.value)


def test_save_pipeline(tmp_path):
    X, y = blobs(120)
    pipe = make_pipeline(FunctionTransformer(), CellClassifier(kernel="linear")).fit(X, y)
    path = save_model(pipe, tmp_path / "pipe")
    header = read_model_header(path)
    assert header["estimator"].endswith("Pipeline") and header["classes"] == [WALL, OBJECT]
    np.testing.assert_array_equal(load_model(path).predict(X), pipe.predict(X))
