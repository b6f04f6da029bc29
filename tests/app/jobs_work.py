"""Top-level work functions for the runner tests (importable by spawned pool workers)."""

from __future__ import annotations

import os
import time


def square(x: int) -> int:
    return x * x


def slow_square(x: int) -> int:
    time.sleep(0.2)
    return x * x


def die(_: int) -> int:  # a worker process that dies mid-job (as an OOM kill would)
    os._exit(9)
