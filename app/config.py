"""One settings object for the app (environment prefix ``MONOOBS_``)."""

from __future__ import annotations

import secrets
from functools import lru_cache
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """App settings; every field can be set as ``MONOOBS_<FIELD>`` in the environment.

    ``database_url`` defaults to a SQLite file in ``data_dir``; ``secret_key`` is generated once
    and kept in ``data_dir/secret_key`` when not given, so sessions survive restarts.
    """

    model_config = SettingsConfigDict(env_prefix="MONOOBS_", extra="ignore")

    data_dir: Path = Path("monoobs-data")
    database_url: str | None = None
    secret_key: str | None = None
    max_upload_mb: float = Field(default=500.0, gt=0)
    #: every request body except uploads (label batches are the largest: ~1.7 MB for 1,000
    #: frames of 48 cells)
    max_body_kb: int = Field(default=4096, gt=0)
    max_zip_images: int = 5000
    #: width x height of one image or video frame, read from its header before decoding (a
    #: decoded frame costs 3 bytes a pixel: 40 million is ~120 MB; 4K UHD is 8.3 million)
    max_image_pixels: int = Field(default=40_000_000, gt=0)
    session_max_age: int = 14 * 24 * 3600
    cookie_secure: bool = False
    #: send ``Server-Timing`` (app / lock / commit durations) on every response; off hides
    #: those timings from clients (bench/concurrency.py needs it on)
    server_timing: bool = True
    login_max_attempts: int = 5
    login_window_seconds: float = 60.0
    frame_format: str = "png"
    #: processes of the local job pool (0: the machine's cores)
    job_workers: int = Field(default=0, ge=0)
    #: jobs running at once (each sends its compute to the pool)
    job_concurrency: int = Field(default=1, ge=1)
    #: ``tcp://host:port`` of a dask.distributed scheduler: jobs compute there instead of the
    #: local pool (video and model files must be reachable by the workers at the same path)
    dask_scheduler: str | None = None
    sqlite_busy_timeout_ms: int = 10_000

    # -- derived ------------------------------------------------------------------------------
    @property
    def db_url(self) -> str:
        """The SQLAlchemy URL: the configured one (``postgresql://`` means psycopg 3) or SQLite."""
        url = self.database_url
        if not url:
            return f"sqlite:///{(self.data_dir / 'monoobs.sqlite3').resolve()}"
        if url.startswith("postgres://"):
            url = "postgresql://" + url[len("postgres://"):]
        if url.startswith("postgresql://"):
            url = "postgresql+psycopg://" + url[len("postgresql://"):]
        return url

    @property
    def is_sqlite(self) -> bool:
        return self.db_url.startswith("sqlite")

    @property
    def max_upload_bytes(self) -> int:
        return int(self.max_upload_mb * 1024 * 1024)

    @property
    def uploads_dir(self) -> Path:
        return self.data_dir / "uploads"

    @property
    def frames_dir(self) -> Path:
        return self.data_dir / "frames"

    @property
    def models_dir(self) -> Path:
        return self.data_dir / "models"

    @property
    def tmp_dir(self) -> Path:
        return self.data_dir / "tmp"

    def ensure_dirs(self) -> None:
        """Create the data directory and its sub-folders."""
        for d in (self.data_dir, self.uploads_dir, self.frames_dir, self.models_dir,
                  self.tmp_dir):
            d.mkdir(parents=True, exist_ok=True)

    def secret(self) -> str:
        """The signing key: the configured one, else the one persisted in ``data_dir``."""
        if self.secret_key:
            return self.secret_key
        self.data_dir.mkdir(parents=True, exist_ok=True)
        path = self.data_dir / "secret_key"
        if not path.exists():
            key = secrets.token_urlsafe(48)
            try:
                with open(path, "x", encoding="ascii") as f:  # first writer wins
                    f.write(key)
                path.chmod(0o600)
            except FileExistsError:
                pass
        self.secret_key = path.read_text(encoding="ascii").strip()
        return self.secret_key


@lru_cache
def get_settings() -> Settings:
    """The process-wide settings (read from the environment once)."""
    return Settings()
