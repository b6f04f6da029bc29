"""Shared fixtures: the real data in ../shared/data, and the CI rule that nothing skips."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.support import IN_CI, require  # noqa: F401  (re-exported for test modules)

REPO = Path(__file__).resolve().parents[1]
SHARED = (REPO / ".." / "shared").resolve()
DATA = SHARED / "data"


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """``../shared/data`` (real, public indoor images, masks and video)."""
    require(DATA.is_dir(), f"{DATA} is missing: check out ../shared beside the repo")
    return DATA


def _gray(path: Path) -> np.ndarray:
    from monoobs.video import read_image

    return read_image(path)


@pytest.fixture(scope="session")
def real_frames(data_dir: Path) -> dict[str, np.ndarray]:
    """Every real still in ../shared/data as grayscale uint8, keyed by a short name."""
    frames: dict[str, np.ndarray] = {}
    for set_dir in ("nyuv2-test-4", "nyuv2-sample", "ade20k-sample"):
        for p in sorted((data_dir / set_dir / "images").iterdir()):
            frames[f"{set_dir}/{p.stem}"] = _gray(p)
    for p in sorted((data_dir / "tum-rgbd-pairs").glob("*.png")):
        frames[f"tum/{p.stem}"] = _gray(p)
    bedroom = sorted((data_dir / "sam2-bedroom-video" / "frames").glob("*.jpg"))
    for p in bedroom[:3]:
        frames[f"bedroom/{p.stem}"] = _gray(p)
    return frames


@pytest.fixture(scope="session")
def tum_pairs(data_dir: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """The two TUM RGB-D (prev, curr) pairs: camera moving forward a few cm."""
    d = data_dir / "tum-rgbd-pairs"
    return [(_gray(d / f"case{i}_prev.png"), _gray(d / f"case{i}_curr.png")) for i in (1, 2)]


@pytest.fixture(scope="session")
def bedroom_frames(data_dir: Path) -> list[np.ndarray]:
    """The first 10 consecutive bedroom frames (960x540)."""
    files = sorted((data_dir / "sam2-bedroom-video" / "frames").glob("*.jpg"))[:10]
    return [_gray(p) for p in files]


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Deselect scikit-learn's array-API estimator checks.

    ``CellClassifier`` computes on NumPy only (no array-API support is claimed), and those
    checks skip themselves unless ``SCIPY_ARRAY_API`` is set; deselecting them keeps the rule
    that nothing skips in CI without hiding a real test.
    """
    keep, drop = [], []
    for item in items:
        (drop if "check_array_api_input" in item.nodeid else keep).append(item)
    if drop:
        config.hook.pytest_deselected(items=drop)
        items[:] = keep
