"""Cell classifiers in the paper's per-class scheme, their search and their model files.

* :mod:`monoobs.classify.base`: the max vote with the unknown rule (:func:`vote`) and
  :class:`VoteClassifier`, the base every per-class learner shares (modes, ``fit``'s prologue,
  ``predict``, ``score``);
* :mod:`monoobs.classify.svm`: :class:`CellClassifier`, the paper's per-class SVMs;
* :mod:`monoobs.classify.boost`: :class:`BoostedCellClassifier`, boosted trees in the same
  scheme (not the paper's learner);
* :mod:`monoobs.classify.search`: :func:`grouped_search`, CV folds grouped by video;
* :mod:`monoobs.classify.modelfile`: model files (:func:`save_model`, :func:`load_model`,
  :func:`save_cell_model`, :func:`load_cell_model`, :class:`ModelError`).

The timing of the SVMs' fast decision function is ``bench/classify.py``.
"""

from monoobs.classify.base import MODES, VoteClassifier, vote
from monoobs.classify.boost import BoostedCellClassifier
from monoobs.classify.modelfile import (
    FORMAT_VERSION,
    ModelError,
    load_cell_model,
    load_model,
    read_model_header,
    save_cell_model,
    save_model,
)
from monoobs.classify.search import grouped_search
from monoobs.classify.svm import KERNELS, CellClassifier, kernel_matrix

__all__ = [
    "FORMAT_VERSION",
    "KERNELS",
    "MODES",
    "BoostedCellClassifier",
    "CellClassifier",
    "ModelError",
    "VoteClassifier",
    "grouped_search",
    "kernel_matrix",
    "load_cell_model",
    "load_model",
    "read_model_header",
    "save_cell_model",
    "save_model",
    "vote",
]
