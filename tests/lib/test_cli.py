import numpy as np

from monoobs.cli import main
from monoobs.io import read_feature_table


def test_help_on_every_command(capsys):
    import pytest

    from monoobs.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert {"features", "demo"} <= set(sub.choices)
    for name in sub.choices:
        with pytest.raises(SystemExit) as e:
            main([name, "--help"])
        assert e.value.code == 0
    capsys.readouterr()


def test_features_on_a_labelled_set(tmp_path, data_dir):
    out = tmp_path / "f.npz"
    assert main(["features", str(data_dir / "nyuv2-test-4"), "--out", str(out), "--quiet"]) == 0
    t = read_feature_table(out)
    assert t["features"].shape[0] == 4 * 48
    assert t["features"].shape[1] == len(t["names"])
    assert set(np.unique(t["label"])) <= {0, 1, 2, 3, 255}
    assert (t["row"].max(), t["col"].max()) == (5, 7)


def test_features_on_a_video_to_csv(tmp_path, data_dir):
    out = tmp_path / "f.csv"
    video = data_dir / "sam2-bedroom-video" / "bedroom.mp4"
    assert main(["features", str(video), "--every", "100", "--set", "fd", "--out", str(out),
                 "--quiet"]) == 0
    lines = out.read_text().splitlines()
    assert lines[0].startswith("source,frame,row,col,label,flow")
    assert len(lines) == 1 + 2 * 72  # frames 0 and 100, 6x12 cells
    assert {ln.split(",")[1] for ln in lines[1:]} == {"0", "100"}


def test_bad_input_exits_with_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.mp4"
    bad.write_text("not a video")
    # an unreadable video is a runtime failure (1); bad arguments are usage errors (2)
    assert main(["features", str(bad), "--out", str(tmp_path / "x.npz")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bad.mp4" in err
    assert main(["features", str(tmp_path / "nope"), "--out", str(tmp_path / "x.npz")]) == 2
    assert main(["features", str(bad), "--out", str(tmp_path / "x.txt")]) == 2
    assert main(["features", str(bad), "--set", "sift", "--out", str(tmp_path / "x.npz")]) == 2
    assert not list(tmp_path.glob("x.*"))


def test_sigterm_cleans_up_like_ctrl_c(tmp_path):
    """A terminated ``monoobs synth`` (SIGTERM, as from ``timeout`` or a job runner) removes its
    partial output folder, like Ctrl-C, and exits 143."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "x"
    proc = subprocess.Popen([sys.executable, "-m", "monoobs", "synth", str(out), "--frames",
                             "5000", "--seed", "1", "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while not list(tmp_path.glob(".x.partial-*")) and time.time() < deadline:
        time.sleep(0.05)
    assert list(tmp_path.glob(".x.partial-*")), "synth never started writing"
    time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143 and "terminated" in err
    assert list(tmp_path.iterdir()) == []


def test_exit_codes_are_documented_and_kept(tmp_path, capsys):
    import pytest

    from monoobs.cli import CLIError, CLIRuntimeError

    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "exit codes:" in out and "1    runtime failure" in out and "2    usage error" in out
    with pytest.raises(SystemExit) as e:  # argparse: usage
        main(["features", "--no-such-option"])
    assert e.value.code == 2
    assert CLIError("x").exit_code == 2 and CLIRuntimeError("x").exit_code == 1
    assert issubclass(CLIRuntimeError, CLIError)


def test_commands_that_need_no_model_do_not_import_scikit_learn(tmp_path):
    """``main`` catches the library's runtime errors without importing their modules
    (scikit-learn alone costs every command ~2.7 s), and still maps them to exit code 1."""
    import subprocess
    import sys

    probe = ("import sys\nfrom monoobs.cli import main\n"
             "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
             "print(sorted(m for m in ('sklearn', 'scipy', 'cv2', 'numba') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip().splitlines()[-1] == "[]"
    bad = tmp_path / "model.joblib"
    bad.write_bytes(b"not a model")
    video = tmp_path / "v.mp4"
    video.write_bytes(b"")
    assert main(["predict", str(bad), str(video), "--out", str(tmp_path / "p.csv")]) == 1
    assert not (tmp_path / "p.csv").exists()
