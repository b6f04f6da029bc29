"""A live ``monoobs serve`` on a free port, for HTTP-level tests (schemathesis, browsers, bench).

    from tests.live_server import start_live_server, stop, add_user, create_token

    url, server = start_live_server(tmp_path / "data", demo=True)
    add_user(tmp_path / "data", "ann", "annotator", "ann-password")
    ...
    stop(server)

The server is a subprocess (``python -m monoobs serve``) with its own data dir; its output goes
to ``DATA/server.log``.  With ``demo=True`` the printed admin password is in
``server.admin_password``.  ``env`` adds environment variables (e.g. ``MONOOBS_DATABASE_URL``
to run on PostgreSQL; pass the same ``env`` to ``add_user``/``create_token``).
"""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PG_HOST = os.environ.get("MONOOBS_TEST_PG_HOST", "127.0.0.1")
PG_PORT = int(os.environ.get("MONOOBS_TEST_PG_PORT", "5432"))
PG_USERS = ("postgres", "root")


def pg_admin_connection():
    """``(autocommit psycopg connection, user)`` to the local PostgreSQL, or ``(None, None)``.

    Tries users postgres and root (trust auth) on databases ``test`` then ``postgres``; use it to
    ``CREATE DATABASE`` a fresh one and pass
    ``MONOOBS_DATABASE_URL=postgresql+psycopg://USER@HOST:PORT/NAME`` to the server.
    """
    try:
        import psycopg
    except ImportError:
        return None, None
    for user in PG_USERS:
        for db in ("test", "postgres"):
            try:
                conn = psycopg.connect(host=PG_HOST, port=PG_PORT, user=user, dbname=db,
                                       autocommit=True, connect_timeout=3)
                return conn, user
            except psycopg.Error:
                continue
    return None, None


@dataclass
class LiveServer:
    base_url: str
    process: subprocess.Popen
    data_dir: Path
    log_path: Path
    admin_password: str | None = None

    def log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(env: dict[str, str] | None) -> dict[str, str]:
    full = {k: v for k, v in os.environ.items() if not k.startswith("MONOOBS_")}
    full["PYTHONPATH"] = str(REPO) + os.pathsep + full.get("PYTHONPATH", "")
    full.update(env or {})
    return full


def start_live_server(data_dir: str | os.PathLike[str], *, demo: bool = False,
                      env: dict[str, str] | None = None, port: int | None = None,
                      timeout: float = 300.0, demo_frames: int | None = None,
                      ) -> tuple[str, LiveServer]:
    """Start the server and wait until it answers; returns ``(base_url, handle)``.

    ``demo_frames`` shortens the demo's synthetic video (default 250 frames, sampled every 50).
    """
    data_dir = Path(data_dir)
    data_dir.mkdir(parents=True, exist_ok=True)
    port = port or free_port()
    log_path = data_dir / "server.log"
    cmd = [sys.executable, "-m", "monoobs", "serve", "--host", "127.0.0.1", "--port", str(port),
           "--data", str(data_dir), "--log-level", "warning"]
    if demo:
        cmd.append("--demo")
        if demo_frames:
            cmd += ["--demo-frames", str(demo_frames)]
    log = open(log_path, "wb")  # noqa: SIM115 - owned by the process handle
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=_env(env), cwd=REPO)
    log.close()
    base = f"http://127.0.0.1:{port}"
    server = LiveServer(base, proc, data_dir, log_path)
    deadline = time.monotonic() + timeout
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"server exited with {proc.returncode}:\n{server.log()[-3000:]}")
        try:
            with urllib.request.urlopen(base + "/login", timeout=2) as r:
                if r.status == 200:
                    break
        except (urllib.error.URLError, ConnectionError, TimeoutError, OSError):
            pass
        if time.monotonic() > deadline:
            stop(server)
            raise RuntimeError(f"server did not start in {timeout:.0f} s:\n{server.log()[-3000:]}")
        time.sleep(0.1)
    m = re.search(r"password \(shown once\): (\S+)", server.log())
    server.admin_password = m.group(1) if m else None
    return base, server


def stop(server: LiveServer, timeout: float = 10.0) -> None:
    """Stop the server process (terminate, then kill)."""
    proc = server.process
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout)


def _cli(args: list[str], data_dir, env, stdin: str | None = None) -> str:
    r = subprocess.run([sys.executable, "-m", "monoobs", *args, "--data", str(data_dir)],
                       input=stdin, capture_output=True, text=True, env=_env(env), cwd=REPO,
                       timeout=120)
    if r.returncode != 0:
        raise RuntimeError(f"monoobs {' '.join(args)} failed ({r.returncode}): {r.stderr.strip()}")
    return r.stdout


def add_user(data_dir, name: str, role: str, password: str, *,
             env: dict[str, str] | None = None) -> None:
    """``monoobs user add NAME --role ROLE --password-stdin`` (works while the server runs)."""
    _cli(["user", "add", name, "--role", role, "--password-stdin"], data_dir, env, password + "\n")


def create_token(data_dir, name: str, *, env: dict[str, str] | None = None) -> str:
    """``monoobs token create NAME``: an API token for ``Authorization: Bearer``."""
    return _cli(["token", "create", name], data_dir, env).strip().splitlines()[-1]


def cli(args: list[str], data_dir, *, env: dict[str, str] | None = None) -> str:
    """Any ``monoobs`` command with ``--data DATA`` appended; returns stdout."""
    return _cli(args, data_dir, env)
