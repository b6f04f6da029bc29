from pathlib import Path

import numpy as np
import pytest

from monoobs.video import VideoError, VideoReader, probe, read_image, write_video


def _video(tmp_path: Path, n: int = 12) -> Path:
    frames = []
    for i in range(n):
        f = np.zeros((96, 128, 3), np.uint8)
        f[:, (i * 8) % 128:(i * 8) % 128 + 8] = 255
        f[0:8, 0:8] = i * 20
        frames.append(f)
    p = tmp_path / "v.avi"
    assert write_video(p, frames, fps=25) == n
    return p


def test_every_nth_with_exact_indices(tmp_path):
    p = _video(tmp_path)
    r = VideoReader(p)
    assert (r.info.width, r.info.height) == (128, 96)
    assert r.info.fps == pytest.approx(25)
    all_frames = list(r.frames())
    assert [f.index for f in all_frames] == list(range(12))
    assert [f.index for f in r.frames(every=5)] == [0, 5, 10]
    assert [f.index for f in r.frames(every=4, start=2)] == [2, 6, 10]
    # each frame's marker square encodes its index
    for f in r.frames(every=3):
        assert abs(int(f.image[2:6, 2:6].mean()) - f.index * 20) <= 6
    np.testing.assert_array_equal(r.read(7), all_frames[7].image)


def test_pairs_give_previous_frames(tmp_path):
    r = VideoReader(_video(tmp_path))
    all_frames = [f.image for f in r.frames()]
    got = list(r.pairs(every=4))
    assert [f.index for f, _ in got] == [0, 4, 8]
    assert got[0][1] is None
    for f, prev in got[1:]:
        np.testing.assert_array_equal(prev, all_frames[f.index - 1])


def test_colour_frames(tmp_path):
    r = VideoReader(_video(tmp_path), color=True)
    f = next(iter(r.frames()))
    assert f.image.shape == (96, 128, 3)


def test_real_mp4_metadata(data_dir):
    info = probe(data_dir / "sam2-bedroom-video" / "bedroom.mp4")
    assert info.frame_count == 200
    assert (info.width, info.height) == (960, 540)


def test_image_folder(data_dir):
    r = VideoReader(data_dir / "sam2-bedroom-video" / "frames")
    assert r.info.is_image_folder and r.info.frame_count == 200
    idx = [f.index for f in r.frames(every=50)]
    assert idx == [0, 50, 100, 150]


@pytest.mark.parametrize("content", [b"", b"this is not a video\n" * 100])
def test_bad_files_raise_video_error(tmp_path, content):
    p = tmp_path / "bad.mp4"
    p.write_bytes(content)
    with pytest.raises(VideoError, match="bad.mp4"):
        VideoReader(p)


def test_truncated_mp4(tmp_path, data_dir):
    src = (data_dir / "sam2-bedroom-video" / "bedroom.mp4").read_bytes()
    p = tmp_path / "cut.mp4"
    p.write_bytes(src[:2000])
    with pytest.raises(VideoError, match="cut.mp4"):
        probe(p)


def test_missing_and_empty_folder(tmp_path):
    with pytest.raises(VideoError, match="no such"):
        VideoReader(tmp_path / "nope.mp4")
    (tmp_path / "empty").mkdir()
    with pytest.raises(VideoError, match="no images"):
        VideoReader(tmp_path / "empty")
    bad = tmp_path / "x.png"
    bad.write_bytes(b"junk")
    with pytest.raises(VideoError, match="not a readable image"):
        read_image(bad)
