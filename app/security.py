"""Passwords (hashlib.scrypt), API tokens (stored as sha256), CSRF tokens, log-in rate limits."""

from __future__ import annotations

import hashlib
import hmac
import secrets
import threading
import time
from collections import deque

# scrypt cost: ~16 MiB, a few tens of ms per hash
_N, _R, _P, _DKLEN = 2**14, 8, 1, 32
TOKEN_PREFIX = "mo_"


def hash_password(password: str) -> str:
    """``scrypt$N$r$p$salt_hex$hash_hex``."""
    salt = secrets.token_bytes(16)
    dk = hashlib.scrypt(password.encode("utf-8"), salt=salt, n=_N, r=_R, p=_P, dklen=_DKLEN,
                        maxmem=64 * 1024 * 1024)
    return f"scrypt${_N}${_R}${_P}${salt.hex()}${dk.hex()}"


def verify_password(password: str, stored: str) -> bool:
    """Constant-time check of ``password`` against a :func:`hash_password` string."""
    try:
        algo, n, r, p, salt_hex, hash_hex = stored.split("$")
        if algo != "scrypt":
            return False
        dk = hashlib.scrypt(password.encode("utf-8"), salt=bytes.fromhex(salt_hex), n=int(n),
                            r=int(r), p=int(p), dklen=len(hash_hex) // 2,
                            maxmem=64 * 1024 * 1024)
    except (ValueError, TypeError):
        return False
    return hmac.compare_digest(dk.hex(), hash_hex)


_DUMMY_HASH: str | None = None


def burn_password_time(password: str) -> None:
    """Spend the time a real check takes (so unknown user names are not revealed by timing)."""
    global _DUMMY_HASH
    if _DUMMY_HASH is None:
        _DUMMY_HASH = hash_password("not a password")
    verify_password(password, _DUMMY_HASH)


def new_api_token() -> str:
    return TOKEN_PREFIX + secrets.token_urlsafe(32)


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def new_session_id() -> str:
    """The random id a session cookie carries (the database keeps its sha256)."""
    return secrets.token_urlsafe(32)


def new_csrf_token() -> str:
    return secrets.token_urlsafe(32)


def csrf_matches(expected: str | None, given: str | None) -> bool:
    return bool(expected) and bool(given) and hmac.compare_digest(str(expected), str(given))


class RateLimiter:
    """Sliding-window limit on failed log-ins, per account and per client address.

    ``check(keys)`` is true when every key is under ``max_attempts`` failures in the last
    ``window`` seconds; ``fail(keys)`` records a failure; ``reset(keys)`` clears on success.
    """

    def __init__(self, max_attempts: int, window: float) -> None:
        self.max_attempts = max_attempts
        self.window = window
        self._hits: dict[str, deque[float]] = {}
        self._lock = threading.Lock()

    def _prune(self, key: str, now: float) -> deque[float]:
        q = self._hits.setdefault(key, deque())
        while q and now - q[0] > self.window:
            q.popleft()
        return q

    def retry_after(self, keys: list[str]) -> float:
        """Seconds until all keys are allowed again (0 when allowed now)."""
        now = time.monotonic()
        wait = 0.0
        with self._lock:
            for k in keys:
                q = self._prune(k, now)
                if len(q) >= self.max_attempts:
                    wait = max(wait, self.window - (now - q[0]))
        return wait

    def fail(self, keys: list[str]) -> None:
        now = time.monotonic()
        with self._lock:
            for k in keys:
                self._prune(k, now).append(now)
            if len(self._hits) > 100_000:  # bound memory under a flood of names
                self._hits = {k: q for k, q in self._hits.items() if q}

    def reset(self, keys: list[str]) -> None:
        with self._lock:
            for k in keys:
                self._hits.pop(k, None)
