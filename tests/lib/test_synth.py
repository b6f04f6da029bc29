"""monoobs.synth: exact masks from known geometry, determinism, layout, video, CLI."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest

from monoobs import synth
from monoobs.cli import main
from monoobs.grid import mask_to_cell_labels
from monoobs.labels import CEILING, FLOOR, OBJECT, WALL
from monoobs.synth import Box, Cylinder, Intrinsics, Opening, Pose, Renderer, Scene, render
from monoobs.synth.scene import footprint
from monoobs.video import VideoReader, read_image

SIZE = (640, 480)


def _rays(size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, float]:
    """Reference ray directions (float64) for a camera at yaw = pitch = roll = 0."""
    K = Intrinsics.from_fov(size)
    w, h = size
    X = (np.arange(w) + 0.5 - K.cx) / K.f
    Y = (np.arange(h) + 0.5 - K.cy) / K.f
    X, Y = np.meshgrid(X, Y)
    return X, -Y, K.f  # world x, world y of the direction (z component is 1)


def _reference(scene: Scene, cam: tuple[float, float, float], size: tuple[int, int]):
    """A float64 per-pixel ray cast of a box room with axis-aligned boxes: (labels, depth, margin)."""
    dx, dy, f = _rays(size)
    dz = np.ones_like(dx)
    o = cam
    hi = (scene.width, scene.height, scene.length)
    with np.errstate(divide="ignore", invalid="ignore"):
        ts = [np.where(d > 0, (hi[k] - o[k]) / d, -o[k] / d) for k, d in enumerate((dx, dy, dz))]
        ts = [np.where(np.isfinite(t) & (t > 0), t, np.inf) for t in ts]
    t = np.minimum.reduce(ts)
    lab = np.full(dx.shape, WALL, np.uint8)
    lab[(ts[1] == t) & (dy < 0)] = FLOOR
    lab[(ts[1] == t) & (dy > 0)] = CEILING
    margin = np.abs(np.sort(np.stack(ts), axis=0)[1] - t) / t  # closeness to a room edge
    for ob in scene.obstacles:
        lo, hi_ = ob.lo, ob.hi
        ol, rays = o, (dx, dy, dz)
        if getattr(ob, "yaw", 0.0):  # a turned box: rays into its own frame
            cx, cz = (lo[0] + hi_[0]) / 2, (lo[2] + hi_[2]) / 2
            c, s = math.cos(ob.yaw), math.sin(ob.yaw)
            ol = (cx + c * (o[0] - cx) - s * (o[2] - cz), o[1], cz + s * (o[0] - cx) + c * (o[2] - cz))
            rays = (c * dx - s * dz, dy, s * dx + c * dz)
        with np.errstate(divide="ignore", invalid="ignore"):
            near = []
            far = []
            for k, d in enumerate(rays):
                a, b = (lo[k] - ol[k]) / d, (hi_[k] - ol[k]) / d
                near.append(np.minimum(a, b))
                far.append(np.maximum(a, b))
        tn, tf = np.maximum.reduce(near), np.minimum.reduce(far)
        hit = (tn < tf) & (tn > 0) & (tn < t)
        lab[hit] = OBJECT
        t = np.where(hit, tn, t)
        margin = np.minimum(margin, np.abs(tf - tn) / tn)
    return lab, t, margin


def _known_scene() -> Scene:
    """A 4 x 3 x 6 m room; a 1 x 1 x 0.5 m box straight ahead, 2 m from the camera."""
    box = Box((1.5, 0.0, 3.0), (2.5, 1.0, 3.5), material="cardboard")
    return Scene(width=4.0, height=3.0, length=6.0, obstacles=(box,), seed=5)


CAM = (2.0, 1.5, 1.0)


def test_mask_and_depth_match_the_geometry_pixel_by_pixel():
    scene = _known_scene()
    rgb, mask, depth = render(scene, Pose(CAM), SIZE)
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
    assert mask.shape == (480, 640) and mask.dtype == np.uint8
    assert depth.dtype == np.float32
    ref, ref_t, margin = _reference(scene, CAM, SIZE)
    clear = margin > 1e-4  # pixels whose centre is not on an edge (float32 vs float64)
    assert clear.mean() > 0.98
    np.testing.assert_array_equal(mask[clear], ref[clear])
    np.testing.assert_allclose(depth[clear], ref_t[clear], rtol=1e-5)


def test_turned_boxes_match_the_geometry():
    boxes = (Box((1.2, 0.0, 2.6), (2.2, 0.9, 3.2), yaw=0.6), Box((2.6, 0.0, 4.0), (3.4, 1.8, 4.3), yaw=-0.9))
    scene = Scene(width=4.0, height=3.0, length=6.0, obstacles=boxes, seed=3, texel_density=32)
    _, mask, depth = render(scene, Pose(CAM), SIZE)
    ref, ref_t, margin = _reference(scene, CAM, SIZE)
    clear = margin > 1e-4
    assert clear.mean() > 0.98 and (ref == OBJECT).mean() > 0.1
    np.testing.assert_array_equal(mask[clear], ref[clear])
    np.testing.assert_allclose(depth[clear], ref_t[clear], rtol=1e-5)


def test_wall_at_known_depth_and_box_at_known_position():
    scene = _known_scene()
    _, mask, depth = render(scene, Pose(CAM), SIZE)
    f = Intrinsics.from_fov(SIZE).f
    # the front wall (z = 6) is 5 m ahead: depth 5 exactly over its projected rectangle
    col0, col1 = 320 - f * 2 / 5, 320 + f * 2 / 5
    row_ceiling, row_floor = 240 - f * 1.5 / 5, 240 + f * 1.5 / 5
    box_top = 240 + f * 0.5 / 2.5  # the box's far top edge (y = 1, z = 3.5)
    r0, r1 = math.ceil(row_ceiling) + 1, math.floor(box_top) - 1
    c0, c1 = math.ceil(col0) + 1, math.floor(col1) - 1
    assert (mask[r0:r1, c0:c1] == WALL).all()
    np.testing.assert_allclose(depth[r0:r1, c0:c1], 5.0, rtol=1e-6)
    assert (mask[: math.floor(row_ceiling) - 1, c0:c1] == CEILING).all()
    # the box's front face (z = 3, 2 m ahead) spans x 1.5..2.5 -> columns 320 -+ f / 4
    bc0, bc1 = math.ceil(320 - f * 0.25) + 1, math.floor(320 + f * 0.25) - 1
    br0 = math.ceil(240 + f * 0.5 / 2) + 1
    assert (mask[br0:, bc0:bc1] == OBJECT).all()
    np.testing.assert_allclose(depth[br0:, bc0:bc1], 2.0, rtol=1e-6)
    # beside the box, below the wall's bottom edge: floor
    assert (mask[math.ceil(row_floor) + 1:, c0:bc0 - 2] == FLOOR).all()
    # cell by cell (80 x 80, any object pixel -> object), derived by hand: the ceiling meets the
    # front wall at row 89 (so cell row 1 is wall), the side walls meet ceiling and floor on the
    # diagonals |Y| = 0.75 |X| (2 m to the walls, 1.5 m to floor and ceiling), which leaves the
    # corner cells mostly wall (cell (5, 0): 37.5% floor) and cell (5, 1) mostly floor; the box
    # spans columns 194..446 from row 340 down
    cells = mask_to_cell_labels(mask)
    W, F, C, B = WALL, FLOOR, CEILING, OBJECT
    expected = np.array([
        [W, C, C, C, C, C, C, W],
        [W, W, W, W, W, W, W, W],
        [W, W, W, W, W, W, W, W],
        [W, W, W, W, W, W, W, W],
        [W, W, B, B, B, B, W, W],
        [W, F, B, B, B, B, F, W],
    ], np.uint8)
    np.testing.assert_array_equal(cells, expected)


def test_cylinder_and_recess_labels():
    cyl = Cylinder(2.0, 3.0, 0.4, 0.0, 0.8)
    scene = Scene(width=4.0, height=3.0, length=6.0, obstacles=(cyl,),
                  openings=(Opening("left", 1.5, 3.5, 2.2, 1.0),), seed=2)
    _, mask, depth = render(scene, Pose(CAM), SIZE)
    f = Intrinsics.from_fov(SIZE).f
    # the cylinder's nearest point is (2, y, 2.6), 1.6 m ahead: the centre column
    row = int(240 + f * 0.75 / 1.6)  # y = 0.75
    assert mask[row, 320] == OBJECT
    assert depth[row, 320] == pytest.approx(1.6, rel=1e-4)
    assert mask[row, 320 + int(f * 0.5 / 1.6)] != OBJECT  # 0.5 m to the side: beyond the radius
    # the top cap (y = 0.8) is seen from above: its centre is 2 m ahead
    row_cap = int(240 + f * 0.7 / 2.0)
    assert mask[row_cap, 320] == OBJECT
    assert depth[row_cap, 320] == pytest.approx(2.0, rel=1e-2)
    # the recess, seen turning 50 degrees left: through the opening, its back wall (x = -1) and
    # its floor are the first things hit, labelled wall and floor, at their own depths
    pose = Pose(CAM, yaw=-math.radians(50))
    _, mask, depth = render(scene, pose, SIZE)
    k = Intrinsics.from_fov(SIZE)
    pts = np.array([[-1.0, 1.0, 2.5], [-0.5, 0.0, 3.0]])
    uv, z = k.project(pose, pts)
    for (c, r), zz, label in zip(uv, z, (WALL, FLOOR), strict=True):
        assert 0 <= c < 640 and 0 <= r < 480
        assert mask[int(r), int(c)] == label
        assert depth[int(r), int(c)] == pytest.approx(zz, rel=0.02)


def test_same_seed_same_bytes_different_seed_different_layout():
    a, b, c = (synth.make_scene(s, "corridor", texel_density=32) for s in (7, 7, 8))
    assert a.describe() == b.describe()
    assert a.describe()["obstacles"] != c.describe()["obstacles"]
    pa = synth.camera_path(a, 30, 25.0, 7)
    pb = synth.camera_path(b, 30, 25.0, 7)
    assert pa == pb
    assert synth.camera_path(a, 10, 25.0, 7) == pa[:10]  # a longer walk starts the same
    ra = Renderer(a, (160, 120))
    rb = Renderer(b, (160, 120))
    for i in (0, 29):
        fa, ma, _ = ra.render(pa[i], frame_index=i)
        fb, mb, _ = rb.render(pb[i], frame_index=i)
        assert fa.tobytes() == fb.tobytes()
        assert ma.tobytes() == mb.tobytes()
    room7, room8 = synth.make_scene(7, "room"), synth.make_scene(8, "room")
    assert (room7.width, room7.length) != (room8.width, room8.length)


def _wall_colour(scene: Scene) -> np.ndarray:
    """Mean colour of the wall pixels of the first frame (no objects in the way counted)."""
    rgb, mask, _ = Renderer(scene, (160, 120)).render(synth.camera_path(scene, 1, 25.0, scene.seed)[0])
    return rgb[mask == WALL].reshape(-1, 3).mean(axis=0)


def test_one_building_shares_its_palette_not_its_layout():
    a = synth.make_scene(3, "corridor", texel_density=32, building=11)
    b = synth.make_scene(4, "corridor", texel_density=32, building=11)
    c = synth.make_scene(4, "corridor", texel_density=32, building=12)
    assert a.palette_seed == b.palette_seed == 11
    assert (a.wall_material, a.floor_material, a.ceiling_material) == (
        b.wall_material, b.floor_material, b.ceiling_material)
    assert a.describe()["obstacles"] != b.describe()["obstacles"]  # its own layout
    # the layout and the walk are the seed's whatever the building
    plain = synth.make_scene(4, "corridor", texel_density=32)
    assert plain.palette_seed is None
    assert b.describe()["obstacles"] == c.describe()["obstacles"] == plain.describe()["obstacles"]
    # walls of one building have one colour (up to lighting); other buildings differ
    ca, cb = _wall_colour(a), _wall_colour(b)
    chroma = lambda v: v / v.sum()  # noqa: E731  (lighting scales brightness, keeps the hue)
    same = np.abs(chroma(ca) - chroma(cb)).max()
    others = [np.abs(chroma(ca) - chroma(_wall_colour(synth.make_scene(4, "corridor", texel_density=32,
                                                                       building=k)))).max()
              for k in range(20, 26)]
    assert same < 0.01, same
    assert max(others) > 3 * same + 0.01, (same, others)
    with pytest.raises(ValueError, match="building"):
        synth.make_scene(1, "room", building=-1)


def test_layouts_vary_and_have_obstacles():
    for kind in ("corridor", "room"):
        seen: set[str] = set()
        turned: set[int] = set()
        for seed in range(6):
            s = synth.make_scene(seed, kind)
            groups = {o.group for o in s.obstacles}
            assert len(groups) >= 3, (kind, seed)
            kinds = {o.kind for o in s.obstacles}
            seen |= kinds
            turned |= {o.group for o in s.obstacles if getattr(o, "yaw", 0.0)}
            assert s.wall_items and s.lights
        assert {"box", "chair", "cylinder", "table", "cabinet", "board"} <= seen, kind
        assert turned, kind  # some obstacles stand at an angle


def test_camera_keeps_clear_of_obstacles_and_moves_forward():
    for kind in ("corridor", "room"):
        s = synth.make_scene(3, kind)
        poses = synth.camera_path(s, 750, 25.0, 3)
        pos = np.array([p.position for p in poses])
        assert (pos[:, 0] > 0.3).all() and (pos[:, 0] < s.width - 0.3).all()
        assert (pos[:, 2] > 0.3).all() and (pos[:, 2] < s.length - 0.3).all()
        for ob in s.obstacles:
            x0, z0, x1, z1 = footprint(ob)
            inside = ((pos[:, 0] > x0 - 0.2) & (pos[:, 0] < x1 + 0.2)
                      & (pos[:, 2] > z0 - 0.2) & (pos[:, 2] < z1 + 0.2))
            assert not inside.any(), (kind, ob)
        step = np.linalg.norm(np.diff(pos[:, [0, 2]], axis=0), axis=1)
        assert 0.005 < step.mean() < 0.05  # metres per frame at 25 fps


def test_frames_look_like_a_scene_not_flat_blocks():
    s = synth.make_scene(1, "corridor")
    rgb, mask, _ = render(s, synth.camera_path(s, 1, 25.0, 1)[0], SIZE)
    gray = rgb.mean(axis=2)
    for label in (WALL, FLOOR):
        vals = gray[mask == label]
        assert vals.size > 1000
        assert vals.std() > 3.0  # textured and shaded, not a flat fill
    assert (mask == OBJECT).any()


def test_object_and_wall_brightness_overlap():
    # over a few scenes the object pixels' brightness range overlaps the walls' widely
    wall_vals, obj_vals = [], []
    for seed, kind in ((0, "corridor"), (1, "room"), (2, "corridor")):
        s = synth.make_scene(seed, kind, texel_density=32)
        for p in synth.camera_path(s, 200, 25.0, seed)[::50]:
            rgb, mask, _ = render(s, p, (160, 120))
            g = rgb.mean(axis=2)
            wall_vals.append(g[mask == WALL])
            obj_vals.append(g[mask == OBJECT])
    w, o = np.concatenate(wall_vals), np.concatenate(obj_vals)
    lo, hi = max(np.percentile(w, 10), np.percentile(o, 10)), min(np.percentile(w, 90), np.percentile(o, 90))
    assert hi - lo > 40


@pytest.fixture(scope="module")
def small_set(tmp_path_factory) -> tuple[Path, synth.Manifest]:
    out = tmp_path_factory.mktemp("synth") / "set"
    calls = []
    m = synth.generate(out, frames=23, seed=4, size=(160, 120), every=10, all_masks=True,
                       progress=lambda d, t: calls.append((d, t)))
    assert calls[-1] == (23, 23) and len(calls) == 23
    return out, m


def test_generate_layout_and_manifest(small_set):
    out, m = small_set
    assert m.indices == [0, 10, 20]
    for sub in ("images", "prev", "masks"):
        assert sorted(p.name for p in (out / sub).iterdir()) == ["000000.png", "000010.png", "000020.png"]
    assert len(list((out / "all_masks").iterdir())) == 23
    d = json.loads((out / "manifest.json").read_text())
    assert d["seed"] == 4 and d["frames"] == 23 and d["every"] == 10 and d["fps"] == 25.0
    assert d["size"] == [160, 120] and d["indices"] == [0, 10, 20] and d["scene"] == "corridor"
    assert synth.Manifest.load(out) == m
    assert synth.is_synth_set(out)
    mask = read_image(out / "masks" / "000010.png")
    assert mask.shape == (120, 160) and set(np.unique(mask)) <= {0, 1, 2, 3}
    np.testing.assert_array_equal(mask, read_image(out / "all_masks" / "000010.png"))
    # prev of frame 10 is frame 9: the same mask file sequence, a nearby but different image
    img, prev = read_image(out / "images" / "000010.png"), read_image(out / "prev" / "000010.png")
    assert img.shape == prev.shape and not np.array_equal(img, prev)
    assert not list(out.parent.glob(".set.partial-*"))


def test_images_are_the_video_frames(small_set):
    out, m = small_set
    reader = VideoReader(out / "video.mp4", color=True, count_frames=True)
    assert len(reader) == m.frames
    assert (reader.info.width, reader.info.height) == tuple(m.size)
    decoded = {fr.index: fr.image for fr in reader.frames(every=m.every)}
    assert sorted(decoded) == m.indices
    for i in m.indices:
        png = read_image(out / "images" / f"{i:06d}.png", color=True).astype(np.float32)
        err = np.abs(decoded[i].astype(np.float32) - png).mean()
        assert err < 12.0, (i, err)  # lossy mp4 of the same frame
    # and not some other frame
    other = read_image(out / "images" / "000020.png", color=True).astype(np.float32)
    assert np.abs(decoded[0].astype(np.float32) - other).mean() > \
        np.abs(decoded[20].astype(np.float32) - other).mean()


def test_generate_is_deterministic(small_set, tmp_path):
    out, _ = small_set
    again = tmp_path / "again"
    synth.generate(again, frames=23, seed=4, size=(160, 120), every=10, all_masks=True)

    def digest(folder: Path) -> str:
        return hashlib.sha256(b"".join(p.read_bytes() for p in sorted(folder.iterdir()))).hexdigest()

    for sub in ("masks", "images", "prev", "all_masks"):
        assert digest(out / sub) == digest(again / sub), sub
    a = json.loads((out / "manifest.json").read_text())
    b = json.loads((again / "manifest.json").read_text())
    assert a == b


def test_labelled_set_reads_with_the_dataset_reader(small_set):
    from monoobs.dataset import read_labelled_set

    out, m = small_set
    ls = read_labelled_set(out)
    assert len(ls) == len(m.indices)
    item = next(iter(ls))
    assert item.prev() is not None
    assert item.mask().shape == (120, 160)


def test_generate_rejects_bad_input(tmp_path):
    with pytest.raises(ValueError, match="size"):
        synth.generate(tmp_path / "a", frames=3, size=(10, 10))
    with pytest.raises(ValueError, match="frames"):
        synth.generate(tmp_path / "a", frames=0)
    with pytest.raises(ValueError, match="scene"):
        synth.generate(tmp_path / "a", frames=3, scene="cave")
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError):
        synth.generate(tmp_path / "busy", frames=2, size=(160, 120))
    assert (tmp_path / "busy" / "notes.txt").read_text() == "mine"
    assert not (tmp_path / "a").exists()


def test_cli_writes_a_set_and_replaces_its_own(tmp_path, capsys):
    out = tmp_path / "cli"
    argv = ["synth", str(out), "--frames", "6", "--seed", "2", "--size", "160x120", "--every", "3",
            "--scene", "room", "--quiet"]
    assert main(argv) == 0
    m = synth.Manifest.load(out)
    assert (m.frames, m.every, m.indices, m.scene, m.size) == (6, 3, [0, 3], "room", (160, 120))
    assert "6 frames" in capsys.readouterr().out
    assert m.building is None
    assert main(argv[:3] + ["4"] + argv[4:]) == 0  # an earlier synth set is replaced
    assert synth.Manifest.load(out).frames == 4
    assert not (out / "masks" / "000003.png").exists() or synth.Manifest.load(out).indices == [0, 3]
    assert main(argv + ["--building", "5"]) == 0
    m = synth.Manifest.load(out)
    assert m.building == 5 and m.scene_params["palette_seed"] == 5


@pytest.mark.parametrize("extra, message", [
    (["--size", "10x10"], "size"),
    (["--size", "big"], "size"),
    (["--frames", "0"], "frames"),
    (["--frames", "ten"], "frames"),
    (["--frames", "100000000000"], "1..1,000,000"),
    (["--every", "0"], "every"),
    (["--scene", "cave"], "scene"),
    (["--seed", "-1"], "seed"),
    (["--building", "-2"], "building"),
    (["--building", "x"], "building"),
])
def test_cli_bad_input_exits_2_with_one_line(tmp_path, capsys, extra, message):
    out = tmp_path / "x"
    assert main(["synth", str(out), "--quiet", "--frames", "2", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("monoobs: error:") and message in err and "\n" not in err
    assert not out.exists()


def test_cli_refuses_a_foreign_folder(tmp_path, capsys):
    out = tmp_path / "photos"
    out.mkdir()
    (out / "a.jpg").write_bytes(b"x")
    assert main(["synth", str(out), "--frames", "2", "--size", "160x120", "--quiet"]) == 2
    assert "not a synthetic set" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["a.jpg"]


def test_contact_sheet(small_set, tmp_path):
    out, m = small_set
    sheet = synth.contact_sheet(out, cols=2, tile_width=80)
    assert sheet.dtype == np.uint8 and sheet.shape == (2 * 120, 2 * 80, 3)  # 3 tiles -> 2 rows
    p = synth.save_contact_sheet(out, tmp_path / "sheet.png", cols=3, tile_width=80)
    assert read_image(p, color=True).shape == (120, 240, 3)


def test_cli_refuses_a_file(tmp_path, capsys):
    out = tmp_path / "video.mp4"
    out.write_bytes(b"x")
    assert main(["synth", str(out), "--frames", "2", "--size", "160x120", "--quiet"]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert out.read_bytes() == b"x"


def test_mask_is_the_same_on_every_machine():
    # masks use IEEE-exact arithmetic only (plus the pose's sin/cos): this digest, taken once,
    # must come out the same wherever the tests run; if it does not, masks are not portable
    scene = Scene(width=4.0, height=3.0, length=6.0,
                  obstacles=(Box((1.5, 0.0, 3.0), (2.5, 1.0, 3.5)), Cylinder(3.0, 4.5, 0.3, 0.0, 0.9)),
                  openings=(Opening("left", 1.5, 3.5, 2.2, 1.0),), seed=1, texel_density=32)
    pose = Pose((2.1, 1.3, 0.8), yaw=-0.3, pitch=-0.05, roll=0.04)
    _, mask, _ = render(scene, pose, (320, 240))
    assert np.bincount(mask.ravel(), minlength=4).tolist() == [47901, 9036, 4855, 15008]
    assert hashlib.sha256(mask.tobytes()).hexdigest() == \
        "9dd0f85096d912bf513b58678fc02cc6591e2b19547b67f73e158a6db40bd63b"


@pytest.mark.parametrize("material", ["paint", "wallpaper", "blocks", "floor_tiles", "acoustic"])
def test_split_rng_shares_parameters_not_noise(material):
    from monoobs.synth import textures

    def tex(noise_seed: int) -> np.ndarray:
        rng = textures.SplitRng(np.random.default_rng(1), np.random.default_rng(noise_seed))
        return textures.make_texture(material, rng, 96, 128, 128.0)

    a, b, c = tex(2), tex(3), tex(2)
    np.testing.assert_array_equal(a, c)  # deterministic
    assert not np.array_equal(a, b)  # each scene its own blotches, grain, tile tones
    # the same paint: mean colour within 3 % (the noise averages out), unlike another palette
    np.testing.assert_allclose(a.mean(axis=(0, 1)), b.mean(axis=(0, 1)), rtol=0.03)
