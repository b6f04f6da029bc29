"""The import contracts of pyproject.toml hold on the real tree and catch a deliberate violation.

The violations are written into a copy of the library renamed ``obscopy`` (so the installed,
editable ``monoobs`` cannot shadow it), checked with the same contracts renamed alike.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LINT = Path(sys.executable).with_name("lint-imports")

pytestmark = pytest.mark.skipif(not LINT.exists(), reason="import-linter is not installed "
                                "(pip install -e '.[dev]')")


def _run(cwd: Path, config: Path | None = None, pythonpath: Path | None = None
         ) -> subprocess.CompletedProcess:
    cmd = [str(LINT), "--no-cache"] + (["--config", str(config)] if config else [])
    env = None
    if pythonpath is not None:
        env = {**os.environ, "PYTHONPATH": str(pythonpath)}
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=300, env=env)


def _toml(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    raise TypeError(value)


def _copy_with_contracts(tmp: Path) -> Path:
    """``tmp/obscopy``: the library with every ``monoobs`` renamed, and ``tmp/pyproject.toml``
    holding the real contracts renamed alike; returns the package directory."""
    pkg = tmp / "obscopy"
    shutil.copytree(ROOT / "monoobs", pkg, ignore=shutil.ignore_patterns("__pycache__"))
    for f in pkg.rglob("*.py"):
        f.write_text(f.read_text().replace("monoobs", "obscopy"))
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    lines = ["[tool.importlinter]"]
    for k, v in cfg.items():
        if k != "contracts":
            lines.append(f"{k} = {_toml([x.replace('monoobs', 'obscopy') for x in v] if isinstance(v, list) else v)}")
    for contract in cfg["contracts"]:
        lines += ["", "[[tool.importlinter.contracts]]"]
        for k, v in contract.items():
            if isinstance(v, list):
                v = [x.replace("monoobs", "obscopy") for x in v]
            elif isinstance(v, str):
                v = v.replace("monoobs", "obscopy")
            lines.append(f"{k} = {_toml(v)}")
    (tmp / "pyproject.toml").write_text("\n".join(lines) + "\n")
    return pkg


def test_the_real_tree_keeps_the_contracts():
    res = _run(ROOT)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "0 broken" in res.stdout


def test_the_copy_keeps_them_too(tmp_path):
    _copy_with_contracts(tmp_path)
    res = _run(tmp_path, tmp_path / "pyproject.toml", tmp_path)
    assert res.returncode == 0, res.stdout + res.stderr


def test_a_web_import_in_the_library_breaks_the_boundary(tmp_path):
    pkg = _copy_with_contracts(tmp_path)
    grid = pkg / "grid.py"
    grid.write_text(grid.read_text() + "\n\ndef _web():\n    import fastapi  # noqa: F401\n")
    res = _run(tmp_path, tmp_path / "pyproject.toml", tmp_path)
    assert res.returncode == 1, res.stdout + res.stderr
    assert "the library never imports the web stack BROKEN" in " ".join(res.stdout.split())
    assert "obscopy.grid -> fastapi" in res.stdout


def test_an_upward_import_breaks_the_layers(tmp_path):
    pkg = _copy_with_contracts(tmp_path)
    smooth = pkg / "smooth.py"  # the import this step removed: smooth -> evaluate (a sibling)
    smooth.write_text(smooth.read_text() + "\n\ndef _up():\n    from obscopy import training  # noqa: F401\n")
    res = _run(tmp_path, tmp_path / "pyproject.toml", tmp_path)
    assert res.returncode == 1, res.stdout + res.stderr
    out = " ".join(res.stdout.split())
    assert "one-way" in out and "BROKEN" in out
    assert "obscopy.smooth -> obscopy.training" in res.stdout
