"""The application factory."""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles
from fastapi.templating import Jinja2Templates

ROOT = Path(__file__).resolve().parents[1]
templates = Jinja2Templates(directory=str(ROOT / "templates"))


def create_app(settings=None) -> FastAPI:
    app = FastAPI(title="monoobs")
    app.mount("/static", StaticFiles(directory=str(ROOT / "static")), name="static")
    return app
