"""Benchmark: ``monoobs features`` and ``monoobs predict`` end to end, at every frame, 640x480.

Prints, in one run:
* the naive per-cell reference (``bench/features.py``'s loop over the reference libraries) in
  frames/s on the same frames, and the library's feature extraction on one core;
* a per-stage profile of the prediction path on one core (decode + grey, features, decision
  function + vote, windowed MRF smoothing, CSV lines);
* ``monoobs features VIDEO --every 1 --set all --out F.npz`` and ``monoobs predict MODEL VIDEO
  --every 1 --smooth --out P.csv`` at ``--workers 1`` and ``2``, as separate processes: frames/s
  of the whole command (start-up, model load, decoding, output included) and the ratio of each
  to the reference;
* the peak RSS of each command (its main process's ``VmHWM``, sampled every 0.05 s; not
  ``wait4``'s ``ru_maxrss``, which Linux floors at this benchmark's own peak) after 100, 1,000
  and 3,000 frames of one video (the real 200-frame bedroom clip resized to 640x480, looped);
* the load average before and after (figures from a busy machine are low: compare the ratios).

It asserts nothing.  ``python bench/cli.py`` (full: about 15 minutes on an idle 2-core machine)
or ``python bench/cli.py --quick`` (300 frames; memory after 100 and 300).

Old against new in one run: ``--baseline DIR`` names a folder holding another version's
``monoobs`` package (e.g. ``git archive REV monoobs | tar -x -C DIR``); every command then runs
with that version too (``PYTHONPATH=DIR``, same interpreter and packages), new and old taking
turns (``--repeat N`` rounds), and their outputs are compared (the CSV byte for byte, the
``.npz`` array for array).
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
DATA = ROOT.parent / "shared" / "data"


def looped_video(path: Path, n: int) -> Path:
    """The bedroom clip's 200 real frames resized to 640x480, looped to ``n`` frames."""
    from monoobs.video import VideoReader, write_video

    src = [cv2.resize(f.image, (640, 480), interpolation=cv2.INTER_AREA)
           for f in VideoReader(DATA / "sam2-bedroom-video" / "bedroom.mp4", color=True).frames()]
    write_video(path, (src[i % len(src)] for i in range(n)), fps=25.0)
    return path


def train(tmp: Path) -> Path:
    """A model as ``monoobs train`` makes it by default (the default recipe, all features) on a
    synthetic 640x480 video."""
    from monoobs import synth
    from monoobs.cli import main

    synth.generate(tmp / "train", frames=121, seed=11, every=8)
    out = tmp / "bench.model"
    if main(["train", str(tmp / "train"), "--out", str(out), "--quiet"]) != 0:
        raise SystemExit("training the benchmark model failed")
    return out


def _tree_cpu(session: int, seen: dict[int, float]) -> None:
    """Record the CPU seconds (user + system) of every live process of ``session``."""
    tick = os.sysconf("SC_CLK_TCK")
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == session:  # field 6 of stat: the session id
            seen[int(d)] = (int(fields[11]) + int(fields[12])) / tick  # utime + stime


def _env(code: Path | None) -> dict[str, str]:
    """The environment of a ``monoobs`` command: ``code``'s package first on the path; and
    PYTHONSAFEPATH, or ``python -m`` would put the working directory (this checkout, when the
    benchmark runs from it) before PYTHONPATH and run this version whatever ``code`` says."""
    env = dict(os.environ, PYTHONSAFEPATH="1")
    if code is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(code), *filter(None, [env.get("PYTHONPATH")])])
    return env


def package_of(code: Path | None) -> str:
    """Where the ``monoobs`` package a command would run comes from."""
    return subprocess.run([sys.executable, "-c", "import monoobs; print(monoobs.__file__)"],
                          env=_env(code), capture_output=True, text=True,
                          check=True).stdout.strip()


def _peak_rss_mb(pid: int) -> float:
    """``VmHWM`` (peak resident set) of a live process in MB; 0 once it has exited."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def run_cli(argv: list[str], code: Path | None = None) -> tuple[float, float, float]:
    """Wall seconds, peak RSS (MB, the main process) and CPU seconds of the whole process
    tree (main, fork server, workers: sampled from /proc every 0.05 s, each process's last
    sample counted) of ``monoobs ARGV`` in its own session; ``code``: a folder whose
    ``monoobs`` package is run instead of this checkout's."""
    import threading

    env = _env(code)
    t0 = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-m", "monoobs", *argv], stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, start_new_session=True, env=env)
    seen: dict[int, float] = {}
    hwm = [0.0]
    done = threading.Event()

    def sample() -> None:
        while not done.wait(0.05):
            _tree_cpu(p.pid, seen)
            hwm[0] = max(hwm[0], _peak_rss_mb(p.pid))

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    # wait for the exit without reaping: the zombie's /proc stat still holds its own CPU time
    # (wait4's figure would add the children it reaped, e.g. workers it forked, which are
    # counted from their own samples)
    os.waitid(os.P_PID, p.pid, os.WEXITED | os.WNOWAIT)
    dt = time.perf_counter() - t0
    done.set()
    sampler.join()
    with open(f"/proc/{p.pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    _, status, usage = os.wait4(p.pid, 0)
    # the main process's own figure is exact; the others' last samples
    seen[p.pid] = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    err = p.stderr.read().decode() if p.stderr else ""
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode != 0:
        raise SystemExit(f"monoobs {' '.join(argv)} failed ({p.returncode}): {err.strip()}")
    # not usage.ru_maxrss: a child's starts at its parent's peak (Linux carries the high-water
    # mark across fork and exec), so it would never read below this benchmark's own RSS
    return dt, hwm[0], sum(seen.values())


def profile(model_path: Path, video: Path, n: int) -> tuple[float, float]:
    """Per-stage CPU ms/frame (this thread's CPU time: a busy machine inflates it less than
    wall time) of the prediction path on one core; returns (features-only fps, whole-path
    fps) from them."""
    from threadpoolctl import threadpool_limits

    from monoobs.cli.models import _csv_rows
    from monoobs.labels import PREDICTION_NAMES
    from monoobs.predict import Smoothing, _WindowSmoother
    from monoobs.training import load_cell_model
    from monoobs.video import VideoReader

    model = load_cell_model(model_path)
    ext, clf = model.named_steps["features"], model.named_steps["classifier"]
    cv2.setNumThreads(1)
    t = dict.fromkeys(("decode", "features", "decision", "smooth", "csv"), 0.0)
    smoother = _WindowSmoother(Smoothing(), [int(c) for c in clf.classes_], clf.unknown_threshold)
    count = 0
    with threadpool_limits(1):
        t0 = time.thread_time()
        for fr, prev in VideoReader(video).pairs(every=1, stop=n):
            t1 = time.thread_time()
            X = ext.transform_frame(fr.image, prev)
            t2 = time.thread_time()
            d = clf.decision_function(X)
            lab = clf.labels_from_decision(d).reshape(6, 8)
            surf = clf.surface_labels(X)  # the surface split's answer (None without one)
            surf = None if surf is None else surf.reshape(6, 8)
            t3 = time.thread_time()
            ready = smoother.push((fr.index, lab, d.reshape(6, 8, -1), 0.0, surf))
            t4 = time.thread_time()
            for p in ready:
                _csv_rows(p.index, p.labels, p.scores, PREDICTION_NAMES)
            t5 = time.thread_time()
            for k, a, b in (("decode", t0, t1), ("features", t1, t2), ("decision", t2, t3),
                            ("smooth", t3, t4), ("csv", t4, t5)):
                t[k] += b - a
            count += 1
            t0 = time.thread_time()
    ms = {k: 1000 * v / count for k, v in t.items()}
    total = sum(ms.values())
    print(f"  one-core profile of the prediction path, CPU ms/frame ({count} frames, "
          f"{getattr(clf, 'support_vectors_', np.zeros((0,))).shape[0]} support vectors): "
          + " + ".join(f"{k} {v:.2f}" for k, v in ms.items())
          + f" = {total:.1f} ms/frame ({1000 / total:.1f} frames/s)")
    return 1000 / ms["features"], 1000 / total


def reference_fps(video: Path, n: int) -> tuple[float, float]:
    """The naive per-cell reference on ``n`` frames: (frames/s, CPU ms/frame)."""
    from features import reference_frame  # bench/features.py

    from monoobs.video import VideoReader

    pairs = [(f.image, p) for f, p in VideoReader(video).pairs(every=1, start=1, stop=n + 1)]
    t0, c0 = time.perf_counter(), time.process_time()
    for f, p in pairs:
        reference_frame(f, p)
    return (len(pairs) / (time.perf_counter() - t0),
            1000 * (time.process_time() - c0) / len(pairs))


def compare_outputs(a: Path, b: Path) -> str:
    """How two outputs of one command differ: "identical", or per ``.npz`` the largest
    absolute and relative difference, or per CSV column the values that differ (text) or the
    largest absolute difference (numbers)."""
    if a.suffix == ".csv":
        if a.read_bytes() == b.read_bytes():
            return "identical"
        import csv

        with a.open(newline="") as fa, b.open(newline="") as fb:
            ra, rb = list(csv.reader(fa)), list(csv.reader(fb))
        if len(ra) != len(rb) or ra[0] != rb[0]:
            return f"DIFFER in shape ({len(ra)} against {len(rb)} rows)"
        parts = []
        for j, name in enumerate(ra[0]):
            va, vb = [r[j] for r in ra[1:]], [r[j] for r in rb[1:]]
            if va == vb:
                continue
            try:
                d = np.abs(np.array(va, float) - np.array(vb, float))
                parts.append(f"{name} max |diff| {d.max():.2g}")
            except ValueError:
                n = sum(x != y for x, y in zip(va, vb, strict=True))
                parts.append(f"{name} in {n} of {len(va)} rows")
        return "DIFFER: " + ", ".join(parts)
    with np.load(a, allow_pickle=False) as x, np.load(b, allow_pickle=False) as y:
        if sorted(x.files) != sorted(y.files):
            return "DIFFER in arrays"
        parts = []
        for k in x.files:
            u, v = x[k], y[k]
            if u.shape != v.shape:
                parts.append(f"{k} in shape")
            elif not np.array_equal(u, v):
                if u.dtype.kind in "fc":
                    d = np.abs(u.astype(float) - v.astype(float))
                    rel = d / np.maximum(np.abs(v.astype(float)), 1e-12)
                    parts.append(f"{k} max |diff| {d.max():.2g} (relative {rel.max():.2g}, "
                                 f"{int((rel > 1e-4).sum())} of {d.size} values over 1e-4)")
                else:
                    parts.append(f"{k} in {int((u != v).sum())} of {u.size} values")
        return "identical" if not parts else "DIFFER: " + "; ".join(parts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="300 frames; memory after 100 and 300")
    ap.add_argument("--frames", type=int, default=None, help="frames of the throughput runs")
    ap.add_argument("--ref-frames", type=int, default=None, help="frames through the naive loop")
    ap.add_argument("--workers", default="1,2", help="worker counts (default 1,2)")
    ap.add_argument("--baseline", type=Path, default=None, metavar="DIR",
                    help="a folder with another version's monoobs package: run every command "
                         "with it too, in turn with this one, and compare the outputs")
    ap.add_argument("--repeat", type=int, default=1, metavar="N",
                    help="rounds of each command (with --baseline: new and old in turn)")
    ap.add_argument("--no-memory", action="store_true", help="skip the RSS-by-length runs")
    args = ap.parse_args()
    if args.baseline is not None:
        if not (args.baseline / "monoobs" / "__init__.py").is_file():
            raise SystemExit(f"--baseline {args.baseline}: no monoobs package there")
        new_pkg, old_pkg = package_of(None), package_of(args.baseline.resolve())
        if new_pkg == old_pkg:
            raise SystemExit(f"--baseline {args.baseline}: the commands would import {new_pkg} "
                             "both times")
        print(f"new: {new_pkg}; old: {old_pkg}")
    frames = args.frames or (300 if args.quick else 3000)
    marks = sorted({m for m in ((100, 300) if args.quick else (100, 1000, 3000)) if m <= frames}
                   | {frames})
    ref_n = args.ref_frames or (2 if args.quick else 4)
    workers = [int(w) for w in args.workers.split(",")]
    load0 = os.getloadavg()
    print(f"monoobs CLI benchmark: 640x480 (bedroom clip looped), every frame, {os.cpu_count()} "
          f"cores, OpenCV {cv2.__version__}; load average {load0[0]:.2f} / {load0[1]:.2f} / "
          f"{load0[2]:.2f} (1 / 5 / 15 min)")
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        videos = {m: looped_video(tmp / f"v{m}.mp4", m) for m in marks}
        video = videos[frames]
        model = train(tmp)
        ref, ref_cpu = reference_fps(video, ref_n)
        print(f"  naive per-cell reference: {ref:.2f} frames/s on one core ({ref_n} frames; "
              f"CPU {ref_cpu:.0f} ms/frame)")
        feat_fps, path_fps = profile(model, video, min(frames, 200))
        # CPU figures against the reference's CPU time (wall against wall below)
        print(f"  library features alone, one core: {feat_fps:.1f} frames/s of CPU "
              f"(x{feat_fps * ref_cpu / 1000:.0f} the reference's CPU); prediction path "
              f"in-process, one core: {path_fps:.1f} frames/s of CPU "
              f"(x{path_fps * ref_cpu / 1000:.0f})")
        rows = []
        codes: list[tuple[str, Path | None]] = [("new", None)]
        if args.baseline is not None:
            codes.append(("old", args.baseline.resolve()))
        for cmd in ("features", "predict"):
            for w in workers:
                runs: dict[str, list[tuple[float, float, float]]] = {k: [] for k, _ in codes}
                outs: dict[str, Path] = {}
                for _ in range(max(1, args.repeat)):
                    for name, code in codes:
                        out = outs[name] = tmp / (f"{name}-" + ("f.npz" if cmd == "features"
                                                               else "p.csv"))
                        argv = (["features", str(video), "--every", "1", "--set", "all",
                                 "--out", str(out)]
                                if cmd == "features" else
                                ["predict", str(model), str(video), "--every", "1", "--smooth",
                                 "--out", str(out)])
                        dt, rss, cpu = run_cli([*argv, "--workers", str(w), "--quiet"], code)
                        runs[name].append((dt, rss, cpu))
                        fps = frames / dt
                        if name == "new":
                            rows.append((cmd, w, fps, rss))
                        label = f" [{name}]" if len(codes) > 1 else ""
                        print(f"  monoobs {cmd} --workers {w}{label}: {frames} frames in "
                              f"{dt:.1f} s = {fps:.1f} frames/s (x{fps / ref:.0f} the reference), "
                              f"peak RSS {rss:.0f} MB; CPU {1000 * cpu / frames:.1f} ms/frame over "
                              f"all its processes (x{ref_cpu * frames / (1000 * cpu):.0f} the "
                              f"reference's); load {os.getloadavg()[0]:.2f}", flush=True)
                if len(codes) > 1:
                    best = {k: (frames / min(r[0] for r in v), 1000 * min(r[2] for r in v) / frames)
                            for k, v in runs.items()}
                    print(f"    best of {len(runs['new'])}: new {best['new'][0]:.1f} frames/s, "
                          f"{best['new'][1]:.1f} ms/frame CPU; old {best['old'][0]:.1f} frames/s, "
                          f"{best['old'][1]:.1f} ms/frame CPU; outputs "
                          + compare_outputs(outs["new"], outs["old"]),
                          flush=True)
                for out in outs.values():
                    out.unlink(missing_ok=True)
        if args.no_memory:
            marks = []
        else:
            print("  peak RSS by video length (--workers 1; the main process, workers not "
                  "counted):")
        for cmd in ("features", "predict"):
            peaks = []
            for m in marks:
                v = videos[m]
                out = tmp / ("m.npz" if cmd == "features" else "m.csv")
                argv = (["features", str(v), "--every", "1", "--set", "all", "--out", str(out)]
                        if cmd == "features" else
                        ["predict", str(model), str(v), "--every", "1", "--smooth", "--out",
                         str(out)])
                if m == frames:
                    peaks.append(next(r[3] for r in rows if r[0] == cmd and r[1] == 1)
                                 if 1 in workers else run_cli([*argv, "--quiet"])[1])
                else:
                    peaks.append(run_cli([*argv, "--quiet"])[1])
                out.unlink(missing_ok=True)
            if not peaks:
                continue
            growth = 100 * (peaks[-1] / peaks[0] - 1)
            print(f"    monoobs {cmd}: " + ", ".join(f"{m} frames {p:.0f} MB"
                                                    for m, p in zip(marks, peaks, strict=True))
                  + f" ({growth:+.1f}% from {marks[0]} to {marks[-1]})", flush=True)
        # the reference again: a shared machine's speed drifts over a run of many minutes, so
        # the summary's ratios use the mean of the reference before and after the commands
        ref_end, ref_cpu_end = reference_fps(video, ref_n)
        ref_mean = (ref + ref_end) / 2
        print(f"  naive per-cell reference again: {ref_end:.2f} frames/s (CPU {ref_cpu_end:.0f} "
              f"ms/frame); before and after: {ref:.2f} / {ref_end:.2f}, mean {ref_mean:.2f}")
        print("  summary, frames/s and ratio to the mean reference (wall):")
        for cmd, w, fps, _ in rows:
            print(f"    monoobs {cmd} --workers {w}: {fps:.1f} frames/s, x{fps / ref_mean:.1f}")
    load1 = os.getloadavg()
    print(f"load average at the end {load1[0]:.2f} / {load1[1]:.2f} / {load1[2]:.2f}"
          + ("  (busy machine: compare the ratios, not the frames/s)" if load0[0] > 1.5 else ""))


if __name__ == "__main__":
    main()
