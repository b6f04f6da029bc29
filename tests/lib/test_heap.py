"""keep_freed_memory: frame-sized temporaries come back from the heap without page faults."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

_PROBE = textwrap.dedent("""
    import resource, sys
    import numpy as np
    from monoobs.heap import keep_freed_memory
    ok = keep_freed_memory() if sys.argv[1] == "on" else None
    for _ in range(5):  # warm up: the heap grows to its working size
        a = np.ones((480, 640)); b = a * 2.0; del a, b
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(100):  # 100 frames of two 2.4 MB float64 temporaries
        a = np.ones((480, 640)); b = a * 2.0; del a, b
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
    print(ok, faults)
""")


def _faults(mode: str) -> tuple[str, int]:
    out = subprocess.run([sys.executable, "-c", _PROBE, mode], capture_output=True, text=True,
                         check=True).stdout.split()
    return out[0], int(out[1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt: Linux only")
def test_freed_frame_buffers_are_reused_without_page_faults():
    ok, on = _faults("on")
    _, off = _faults("off")
    assert ok == "True"
    # without it every 2.4 MB block is mmapped afresh: ~590 pages each, 200 blocks
    assert off > 50_000, off
    assert on < 2_000, on


def test_the_cli_and_pool_workers_keep_freed_memory(monkeypatch, tmp_path):
    """main() and the pool workers' set-up call it (a regression would bring the faults back)."""
    import threadpoolctl

    import monoobs.heap
    from monoobs import predict
    from monoobs.cli import main

    calls: list[int] = []
    monkeypatch.setattr(monoobs.heap, "keep_freed_memory", lambda: calls.append(1) or True)
    # the worker set-up's other process-wide effects stay out of this test process
    monkeypatch.setattr(threadpoolctl, "threadpool_limits", lambda *a, **k: None)
    monkeypatch.setattr(predict, "_WORKER_READY", False)
    rc = main(["predict", str(tmp_path / "missing.model"), str(tmp_path / "missing.mp4"),
               "--out", str(tmp_path / "p.csv")])
    assert rc in (1, 2) and calls == [1]
    predict._worker_init(opencv_threads=False)
    assert calls == [1, 1]
