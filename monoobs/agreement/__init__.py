"""Inter-annotator agreement on cell labels (issue #10; the paper's section VI).

Build a :class:`Ratings` table (from arrays, from ``(video, frame_index, row, col, annotator,
label)`` records, from the app's ``export.csv`` or from one mask set per annotator, see
:mod:`monoobs.agreement.io`), then call :func:`agreement_report` for everything at once, or the
single statistics on ``Coded.of(ratings, classes)``.  numpy only; see ``docs/agreement.md``.
"""

from __future__ import annotations

from monoobs.agreement.alpha import KrippendorffAlpha, krippendorff_alpha
from monoobs.agreement.bootstrap import frame_weights, landis_koch
from monoobs.agreement.consensus import Consensus, DawidSkene, dawid_skene, majority_vote
from monoobs.agreement.kappa import (
    COHEN_SE_FORMULA,
    CategoryKappa,
    CohenKappa,
    FleissKappa,
    PercentAgreement,
    cohen_kappa,
    fleiss_kappa,
    kappa_matrix,
    pairwise_cohen,
    percent_agreement,
)
from monoobs.agreement.ratings import CATEGORIES, Coded, Ratings, categories_for
from monoobs.agreement.summary import AgreementReport, AnnotatorAgreement, agreement_report

__all__ = [
    "CATEGORIES", "COHEN_SE_FORMULA", "AgreementReport", "AnnotatorAgreement", "CategoryKappa",
    "CohenKappa", "Coded", "Consensus", "DawidSkene", "FleissKappa", "KrippendorffAlpha",
    "PercentAgreement", "Ratings", "agreement_report", "categories_for", "cohen_kappa",
    "dawid_skene", "fleiss_kappa", "frame_weights", "kappa_matrix", "krippendorff_alpha",
    "landis_koch", "majority_vote", "pairwise_cohen", "percent_agreement",
]
