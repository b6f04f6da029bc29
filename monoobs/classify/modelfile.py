"""Model files: a JSON header followed by a pickle, checked before anything is unpickled.

File layout: ``MONOOBS-MODEL\n``, the header length in bytes as ASCII digits and ``\n``, the
UTF-8 JSON header (format version, estimator, parameters, classes, feature layout, training
summary, library versions, free metadata, the payload's SHA-256), then the pickled model.

Pickles run code when loaded, so **load only model files you trust** (your own).  The header
can be read safely with :func:`read_model_header` without unpickling anything.

:func:`save_model` / :func:`load_model` take any fitted estimator; :func:`save_cell_model` /
:func:`load_cell_model` are the same for a cell pipeline (features + classifier), whose
feature layout is recorded and checked on load against what this code computes.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import pickle
import platform
import warnings
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from numbers import Integral, Real
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import scipy
import sklearn
from sklearn.base import BaseEstimator
from sklearn.pipeline import Pipeline
from sklearn.utils.validation import check_is_fitted

import monoobs
from monoobs.extract import FeatureExtractor
from monoobs.labels import UNLABELLED

__all__ = [
    "FORMAT_VERSION",
    "ModelError",
    "load_cell_model",
    "load_model",
    "read_model_header",
    "save_cell_model",
    "save_model",
]


class LabelledRows(Protocol):
    """What :func:`save_cell_model` reads of a training table: the cell labels."""

    y: np.ndarray


FORMAT_VERSION = 1
MAGIC = b"MONOOBS-MODEL\n"


class ModelError(ValueError):
    """A model file that cannot be used: not a model, wrong version, corrupt, wrong layout."""


def _jsonable(value: Any) -> Any:
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, Integral):
        return int(value)
    if isinstance(value, Real):
        return float(value)
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [_jsonable(v) for v in value]
    return repr(value)


def _monoobs_version() -> str:
    # under some import paths (setuptools' editable finder) ``monoobs`` loads as a namespace
    # package without running ``__init__``, so fall back to the installed metadata
    v = getattr(monoobs, "__version__", None)
    if v is None:
        try:
            v = importlib.metadata.version("monoobs")
        except importlib.metadata.PackageNotFoundError:
            v = "unknown"
    return str(v)


def _final_step(model: Any) -> Any:
    steps = getattr(model, "steps", None)
    return steps[-1][1] if steps else model


def save_model(model: BaseEstimator, path: str | os.PathLike, *,
               metadata: Mapping[str, Any] | None = None,
               feature_names: Sequence[str] | None = None) -> Path:
    """Write a fitted model with a JSON header: format version, feature layout, parameters,
    library versions and a training summary.

    File layout: ``MONOOBS-MODEL\\n``, the header length in bytes as ASCII digits and ``\\n``,
    the UTF-8 JSON header, then the pickled model.  The header records the payload's SHA-256.
    The file is written to a temporary name and renamed, so a crash never leaves half a model.

    Parameters
    ----------
    model : fitted estimator (``CellClassifier``, a ``Pipeline``, ...)
    path : destination
    metadata : dict, optional
        Free-form JSON-able facts to keep (training sets, notes); stored under ``metadata``.
    feature_names : sequence of str, optional
        Column names of ``X``; default ``model.feature_names_in_`` if the model has them.

    Returns
    -------
    Path
    """
    check_is_fitted(model)
    path = Path(path)
    n_features = getattr(model, "n_features_in_", None)
    if feature_names is None and hasattr(model, "feature_names_in_"):
        feature_names = [str(n) for n in model.feature_names_in_]
    if feature_names is not None:
        feature_names = [str(n) for n in feature_names]
        if n_features is not None and len(feature_names) != n_features:
            raise ValueError(
                f"feature_names has {len(feature_names)} names but the model was fitted on {n_features} features"
            )
        n_features = len(feature_names)
    payload = pickle.dumps(model, protocol=pickle.HIGHEST_PROTOCOL)
    final = _final_step(model)
    header = {
        "format": "monoobs-model",
        "format_version": FORMAT_VERSION,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "estimator": f"{type(model).__module__}.{type(model).__qualname__}",
        "params": _jsonable(model.get_params(deep=False)),
        "classes": _jsonable(getattr(final, "classes_", None)),
        "n_features": None if n_features is None else int(n_features),
        "feature_names": feature_names,
        "training": _jsonable(getattr(final, "training_summary_", None)),
        "versions": {"monoobs": _monoobs_version(), "numpy": np.__version__,
                     "scipy": scipy.__version__, "sklearn": sklearn.__version__,
                     "python": platform.python_version()},
        "metadata": _jsonable(dict(metadata or {})),
        "payload_sha256": hashlib.sha256(payload).hexdigest(),
        "payload_bytes": len(payload),
    }
    head = json.dumps(header, sort_keys=True).encode("utf-8")
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(MAGIC + str(len(head)).encode("ascii") + b"\n" + head + payload)
    os.replace(tmp, path)
    return path


def _read(path: Path) -> tuple[dict, bytes]:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ModelError(f"{path}: no such model file") from None
    except OSError as e:
        raise ModelError(f"{path}: cannot read model file ({e.strerror})") from None
    if not data.startswith(MAGIC):
        raise ModelError(f"{path}: not a monoobs model file (no {MAGIC.strip().decode()} header)")
    rest = data[len(MAGIC):]
    line, sep, rest = rest.partition(b"\n")
    if not sep or not line.isdigit() or int(line) > len(rest):
        raise ModelError(f"{path}: corrupt model file (bad header length)")
    n = int(line)
    try:
        header = json.loads(rest[:n].decode("utf-8"))
        if not isinstance(header, dict):
            raise ValueError
    except ValueError:
        raise ModelError(f"{path}: corrupt model file (header is not valid JSON)") from None
    return header, rest[n:]


def read_model_header(path: str | os.PathLike) -> dict:
    """The JSON header of a model file, read without unpickling (safe on any file).

    Raises
    ------
    ModelError
        If the file is missing, not a model file or its header is corrupt.
    """
    return _read(Path(path))[0]


def load_model(path: str | os.PathLike, *,
               expected_feature_names: Sequence[str] | None = None) -> Any:
    """Load a model written by :func:`save_model`.

    **Trust**: the payload is a pickle, which can run arbitrary code; load only files you
    trust.  Every check that needs no unpickling (magic, header, format version, checksum,
    feature layout) runs first.

    Parameters
    ----------
    path : model file
    expected_feature_names : sequence of str, optional
        The feature layout the caller will feed; a model recorded with other names, order or
        count is refused.

    Returns
    -------
    the fitted estimator; its header is attached as ``model_header_`` when possible

    Raises
    ------
    ModelError
        One line naming the file and the problem.
    """
    path = Path(path)
    header, payload = _read(path)
    if header.get("format") != "monoobs-model":
        raise ModelError(f"{path}: not a monoobs model file (header format {header.get('format')!r})")
    version = header.get("format_version")
    if version != FORMAT_VERSION:
        raise ModelError(
            f"{path}: model format version {version!r} is not supported "
            f"(this monoobs {_monoobs_version()} reads version {FORMAT_VERSION}); re-train the model"
        )
    if hashlib.sha256(payload).hexdigest() != header.get("payload_sha256"):
        raise ModelError(f"{path}: corrupt model file (payload checksum mismatch)")
    if expected_feature_names is not None:
        _check_layout(path, header, [str(n) for n in expected_feature_names])
    saved = header.get("versions", {}).get("sklearn")
    if saved != sklearn.__version__:
        warnings.warn(f"{path}: model saved with scikit-learn {saved}, running {sklearn.__version__}",
                      UserWarning, stacklevel=2)
    try:
        model = pickle.loads(payload)
    except Exception as e:  # noqa: BLE001 - any unpickling failure is a bad model file
        raise ModelError(f"{path}: model payload cannot be loaded ({type(e).__name__}: {e})") from None
    try:
        model.model_header_ = header
    except AttributeError:
        pass
    return model


def _check_layout(path: Path, header: dict, expected: list[str]) -> None:
    names = header.get("feature_names")
    if names is None:
        raise ModelError(f"{path}: model records no feature names, so its layout cannot be checked")
    if names == expected:
        return
    if len(names) != len(expected):
        raise ModelError(
            f"{path}: feature layout differs: model has {len(names)} features, expected {len(expected)}"
        )
    i = next(i for i, (a, b) in enumerate(zip(names, expected, strict=True)) if a != b)
    raise ModelError(
        f"{path}: feature layout differs at column {i}: model has {names[i]!r}, expected {expected[i]!r}"
    )


def save_cell_model(model: Pipeline, path: str | os.PathLike[str], *, table: LabelledRows,
                    sets: Sequence[str], extra: Mapping[str, Any] | None = None) -> Path:
    """Write a trained pipeline with its feature layout and training summary.

    Parameters
    ----------
    model : a fitted ``Pipeline([("features", FeatureExtractor), ("classifier", ...)])``
    path : destination (written whole or not at all, as :func:`save_model`)
    table : the training cells (a :class:`monoobs.training.CellTable`; only its labels ``y``
        are read)
    sets : names of the training sets
    extra : more JSON-able metadata

    Returns
    -------
    Path
    """
    ext: FeatureExtractor = model.named_steps["features"]
    clf = model.named_steps["classifier"]
    y = table.y[table.y != UNLABELLED]
    meta = {
        "kind": "monoobs-cell-pipeline",
        "features": list(ext.families_),
        "cell_size": ext.cell_size,
        "edge": ext.edge,
        "n_components": ext.n_components,
        "training_sets": list(sets),
        "training_cells": int(len(y)),
        "training_label_counts": {str(int(k)): int(v) for k, v in zip(*np.unique(y, return_counts=True), strict=True)},
        "search": getattr(clf, "search_results", None),
        "context": list(getattr(ext, "context_parts_", ()) or []) or None,
        "smoothing": {k: v for k, v in (getattr(clf, "smoothing", None) or {}).items()
                      if k != "trials"} or None,
        "object_threshold": (float(clf.object_threshold)
                             if getattr(clf, "object_threshold", None) is not None else None),
        **dict(extra or {}),
    }
    return save_model(model, path, metadata=meta, feature_names=list(ext.get_feature_names_out()))


def load_cell_model(path: str | os.PathLike[str]) -> Pipeline:
    """Load a model file and check it fits this code's feature layout.

    Raises
    ------
    ModelError
        Not a model file, another format version, not a cell pipeline, or a feature layout
        (names / widths) that this version of the features does not produce.
    """
    model = load_model(path)
    if not isinstance(model, Pipeline) or "features" not in model.named_steps:
        raise ModelError(f"{path}: not a monoobs cell model (expected a features + classifier pipeline)")
    ext: FeatureExtractor = model.named_steps["features"]
    header = getattr(model, "model_header_", {}) or {}
    names = header.get("feature_names")
    probe = np.zeros((ext.cell_size, ext.cell_size), np.uint8)
    probe[::7, ::5] = 200
    try:
        width = ext.transform_frame(probe).shape[1]
    except Exception as exc:  # noqa: BLE001 - any failure here means the layout changed
        raise ModelError(f"{path}: model's feature extractor no longer runs ({exc})") from None
    if names is not None and width != len(names):
        raise ModelError(
            f"{path}: feature layout differs: model has {len(names)} features, "
            f"this monoobs computes {width} for {list(ext.families_)}; re-train the model"
        )
    if names is not None:  # same width is not enough: the columns must mean the same
        try:
            ours = [str(n) for n in ext.get_feature_names_out()]
        except Exception as exc:  # noqa: BLE001 - any failure here means the layout changed
            raise ModelError(f"{path}: model's feature extractor no longer names its columns "
                             f"({exc})") from None
        if ours != [str(n) for n in names]:
            k = next(i for i, (a, b) in enumerate(zip(names, ours, strict=False)) if a != b)
            raise ModelError(f"{path}: feature layout differs: column {k} is {names[k]!r} in the "
                             f"model but {ours[k]!r} here; re-train the model")
    return model
