"""The app's structure: no import cycles, services without the web stack, the CLI through
the ``monoobs.commands`` entry point, the library never importing ``app``."""

from __future__ import annotations

import ast
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
WEB = ("fastapi", "starlette", "uvicorn", "jinja2", "python_multipart")


def _modules() -> dict[str, set[str]]:
    """``{module: app modules it imports}`` for every module of the app package."""
    graph: dict[str, set[str]] = {}
    for path in sorted((ROOT / "app").rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        name = ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                deps.add(node.module)
                deps.update(f"{node.module}.{a.name}" for a in node.names)
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names)
        graph[name] = deps
    return graph


def test_app_has_no_import_cycles():
    graph = _modules()
    edges = {m: {d for d in deps if d in graph and d != m} for m, deps in graph.items()}
    state: dict[str, int] = {}

    def visit(m: str, stack: list[str]) -> None:
        state[m] = 1
        for d in sorted(edges[m]):
            if state.get(d) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*stack, m, d]))
            if d not in state:
                visit(d, [*stack, m])
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m, [])


def test_layers_are_one_way():
    """Services (and schemas, policy, models) import neither the web stack nor routes/pages."""
    for name, deps in _modules().items():
        leaf = name.rsplit(".", 1)[-1]
        if leaf in ("service", "schemas") or name in ("app.policy", "app.models", "app.db", "app.constants"):
            web = sorted(d for d in deps if d.split(".")[0] in WEB)
            upward = sorted(d for d in deps if d.rsplit(".", 1)[-1] in ("routes", "pages")
                            or d.startswith(("app.main", "app.deps", "app.cli")))
            assert not web and not upward, (name, web, upward)


def test_the_cli_finds_the_web_commands_through_the_entry_point():
    (ep,) = [e for e in entry_points(group="monoobs.commands") if e.name == "app"]
    assert ep.value == "app.cli:register"
    from monoobs.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert {"serve", "db", "user", "token", "project"} <= set(sub.choices)  # type: ignore[arg-type]
    assert sub.choices["serve"].get_default("func").__name__ == "run_serve"  # type: ignore[index]


def test_the_library_never_imports_app():
    code = ("import sys, pkgutil, importlib, monoobs\n"
            "for m in pkgutil.walk_packages(monoobs.__path__, 'monoobs.'):\n"
            "    if not m.name.endswith('__main__'):\n"
            "        importlib.import_module(m.name)\n"
            f"bad = sorted(n for n in sys.modules if n.split('.')[0] in {('app', 'sqlalchemy') + WEB!r})\n"
            "assert not bad, bad\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]


def test_registering_the_web_commands_stays_light():
    """Every ``monoobs`` run registers the web commands: that imports no SQLAlchemy, FastAPI
    or pydantic (they load when a web command runs)."""
    code = ("import sys\nfrom monoobs.cli import build_parser\nbuild_parser()\n"
            "bad = sorted({n.split('.')[0] for n in sys.modules} & "
            "{'sqlalchemy', 'fastapi', 'starlette', 'pydantic', 'uvicorn'})\n"
            "assert not bad, bad\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
