"""Values shared by the models, the schemas, the policy, the pages and the CLI.

Importable without SQLAlchemy or FastAPI: ``app.cli`` registers its commands in every
``monoobs`` run and reads its defaults and choices from here.
"""

from __future__ import annotations

from enum import StrEnum

from monoobs.grid import DEFAULT_CELL_SIZE


class Role(StrEnum):
    """A user's role (stored as its value; ``Role.ADMIN == "admin"``)."""

    ADMIN = "admin"
    REVIEWER = "reviewer"
    ANNOTATOR = "annotator"


#: the role names, in order (the ``users.role`` check constraint allows exactly these)
ROLES: tuple[str, ...] = tuple(r.value for r in Role)

#: a new project's sampling step (every Nth frame) and annotators per frame; its cell size is
#: the library's :data:`monoobs.grid.DEFAULT_CELL_SIZE`
DEFAULT_EVERY = 50
DEFAULT_OVERLAP = 1

__all__ = ["DEFAULT_CELL_SIZE", "DEFAULT_EVERY", "DEFAULT_OVERLAP", "ROLES", "Role"]
