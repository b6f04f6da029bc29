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
    """Log-in throttling, counted **before** the password is checked (so parallel guesses
    cannot all slip past the check), after OWASP's advice: limit per account *and* address
    together, per address, and per account with a slower, longer window.

    * ``pair:ACCOUNT|ADDRESS``: ``max_attempts`` in ``window`` seconds (5 in 60 s): one
      client guessing one account.  The right password from another address still works.
    * ``addr:ADDRESS``: ``4 x max_attempts`` in ``window``: one client spraying many accounts.
    * ``acct:ACCOUNT``: ``20 x max_attempts`` in ``10 x window`` (100 in 10 min): many
      clients guessing one account; only this one can refuse the right password, and only
      after a hundred guesses.

    :meth:`attempt` counts the attempt under every key and returns 0, or, when a key is full,
    counts nothing and returns the seconds to wait; :meth:`succeeded` takes a successful
    attempt back out (and clears the pair's failures).
    """

    def __init__(self, max_attempts: int, window: float) -> None:
        self.max_attempts = max_attempts
        self.window = window
        self._hits: dict[str, deque[float]] = {}
        self._lock = threading.Lock()

    def _limits(self, account: str, address: str) -> list[tuple[str, int, float]]:
        m, w = self.max_attempts, self.window
        return [(f"pair:{account}|{address}", m, w), (f"addr:{address}", 4 * m, w),
                (f"acct:{account}", 20 * m, 10 * w)]

    def _prune(self, key: str, now: float, window: float) -> deque[float]:
        q = self._hits.setdefault(key, deque())
        while q and now - q[0] > window:
            q.popleft()
        return q

    def attempt(self, account: str, address: str) -> float:
        """Count one log-in attempt; 0 when it may go ahead, else seconds to wait."""
        now = time.monotonic()
        limits = self._limits(account, address)
        with self._lock:
            wait = 0.0
            for key, most, window in limits:
                q = self._prune(key, now, window)
                if len(q) >= most:
                    wait = max(wait, window - (now - q[0]))
            if wait > 0:
                return wait
            for key, _, window in limits:
                self._prune(key, now, window).append(now)
            if len(self._hits) > 100_000:  # bound memory under a flood of names
                self._hits = {k: q for k, q in self._hits.items() if q}
        return 0.0

    def succeeded(self, account: str, address: str) -> None:
        """A correct password: the pair's failures are cleared, the attempt is taken back
        from the address's and the account's counts."""
        with self._lock:
            for key, _, _ in self._limits(account, address):
                q = self._hits.get(key)
                if key.startswith("pair:"):
                    self._hits.pop(key, None)
                elif q:
                    q.pop()

    def reset(self, keys: list[str]) -> None:
        """Forget the given keys (``addr:...``, ``acct:...``, ``pair:...``)."""
        with self._lock:
            for k in keys:
                self._hits.pop(k, None)
