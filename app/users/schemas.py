"""Request and response models of the users, sessions and tokens API."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from app.policy import Role
from app.schemas import Name, UTCDateTime


class UserOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    name: str
    role: str
    is_active: bool


class UserCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: Name
    role: Role = Role.ANNOTATOR
    password: Annotated[str, Field(min_length=8, max_length=200)] | None = None


class TokenCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    user: Name | None = Field(default=None, description="admins may create a token for another user")
    name: Annotated[str, Field(max_length=64, pattern=r"^[\w .-]*$")] = ""


class UserUpdate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    is_active: bool = Field(description="false: deactivate (revokes every session and token "
                                        "of the user at once); true: allow log-in again")


class TokenOut(BaseModel):
    token: str
    user: str


class TokenInfo(BaseModel):
    """An API token as listed (never the token itself, which is shown only once)."""

    id: int
    user: str
    name: str
    created_at: UTCDateTime
    revoked_at: UTCDateTime | None


class PasswordChange(BaseModel):
    """The caller's own password change (``POST /api/me/password``)."""

    model_config = ConfigDict(extra="forbid")
    current_password: Annotated[str, Field(min_length=1, max_length=1000)]
    new_password: Annotated[str, Field(min_length=8, max_length=200)]


class PasswordReset(BaseModel):
    """An admin's reset of another account's password (``POST /api/users/{name}/password``)."""

    model_config = ConfigDict(extra="forbid")
    password: Annotated[str, Field(min_length=8, max_length=200)]


class PasswordChanged(BaseModel):
    """The answer to a password change or reset."""

    user: str
    sessions_revoked: int = Field(description="browser sessions logged out by the change "
                                              "(the caller's own session is kept)")
