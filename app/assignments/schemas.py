"""Response models of the assignments API (progress)."""

from __future__ import annotations

from pydantic import BaseModel


class Progress(BaseModel):
    done: int
    assigned: int
