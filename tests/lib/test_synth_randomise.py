"""monoobs.synth.randomise: seeded looks within their ranges, exact masks, the CLI's options."""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest

from monoobs import synth
from monoobs.cli import main
from monoobs.synth import PRESETS, CameraEffects, Randomisation, randomise_scene, sample_look
from monoobs.synth.randomise import (
    FURNITURE,
    HOME_FURNITURE,
    HOME_OBJECTS,
    HOME_WALLS,
    LIMITS,
    _overlap,
    clutter_props,
)
from monoobs.synth.scene import footprint, make_scene
from monoobs.video import read_image

SMALL = (160, 120)


def _digest(folder: Path) -> str:
    return hashlib.sha256(b"".join(p.read_bytes() for p in sorted(folder.iterdir()))).hexdigest()


def _union(fps):
    return (min(f[0] for f in fps), min(f[1] for f in fps), max(f[2] for f in fps), max(f[3] for f in fps))


# -- the spec ----------------------------------------------------------------------------------
@pytest.mark.parametrize("kw, message", [
    ({"gain": (1.5, 1.0)}, "lo <= hi"),
    ({"gain": (0.1, 1.0)}, "out of range"),
    ({"jpeg": (0.0, 50.0)}, "quality"),
    ({"jpeg": (50.0, 101.0)}, "out of range"),
    ({"window": 1.5}, "out of range"),
    ({"clutter": (1.0,)}, "pair"),
    ({"read_noise": (float("nan"), 2.0)}, "lo <= hi"),
])
def test_bad_spec_is_a_value_error(kw, message):
    with pytest.raises(ValueError, match=message):
        Randomisation(**kw)


def test_spec_round_trips_and_rejects_unknown_names():
    spec = PRESETS["strong"].with_overrides(jpeg=(60, 70), camera_height=None)
    assert Randomisation.from_dict(json.loads(json.dumps(spec.to_dict()))) == spec
    assert spec.jpeg == (60.0, 70.0) and spec.camera_height is None
    with pytest.raises(ValueError, match="unknown randomisation parameter 'blurr'"):
        spec.with_overrides(blurr=(0, 1))
    with pytest.raises(ValueError, match="unknown"):
        Randomisation.from_dict({"gain": [1, 1], "sharpness": 2})
    assert synth.DEFAULT_PRESET == "home"  # the CLI's --randomise const
    for spec in PRESETS.values():  # every preset is inside the hard limits (validated on build)
        assert set(spec.to_dict()) == set(LIMITS)


@pytest.mark.parametrize("preset", ["home", "strong"])
def test_looks_are_seeded_and_stay_within_their_ranges(preset):
    spec = PRESETS[preset]
    looks = [sample_look(spec, seed) for seed in range(60)]
    assert looks[7] == sample_look(spec, 7)
    assert len({lk.gain for lk in looks}) == 60  # every video its own draw
    for lk in looks:
        for name in ("exposure", "gain", "contrast", "gradient", "vignette", "white_balance", "tint", "saturation", "gamma",
                     "read_noise", "shot_noise", "defocus", "motion_blur", "clutter",
                     "camera_height", "pitch_deg"):
            lo, hi = getattr(spec, name)
            assert lo <= getattr(lk, name) <= hi, (name, getattr(lk, name))
        assert spec.jpeg[0] - 0.5 <= lk.jpeg <= spec.jpeg[1] + 0.5
        assert lk.floor_material in ("wood", "carpet", "floor_tiles")
        assert all(0.05 <= c <= 0.95 for c in lk.wall_rgb)
    # the probabilities: about home_palette and window of the videos (60 draws: +-0.2)
    assert abs(np.mean([lk.home_palette for lk in looks]) - spec.home_palette) < 0.2
    assert abs(np.mean([lk.window for lk in looks]) - spec.window) < 0.2
    never = spec.with_overrides(home_palette=0.0, window=0.0)
    assert not any(sample_look(never, s).home_palette or sample_look(never, s).window for s in range(20))


def test_one_range_does_not_shift_the_others():
    a = sample_look(PRESETS["home"], 5)
    b = sample_look(PRESETS["home"].with_overrides(jpeg=(0, 0), home_palette=1.0), 5)
    assert (a.gain, a.read_noise, a.camera_height, a.wall_rgb) == (b.gain, b.read_noise, b.camera_height, b.wall_rgb)
    assert b.jpeg == 0 and b.home_palette


# -- geometry and materials -------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["corridor", "room"])
def test_clutter_keeps_out_of_the_lane_and_the_openings(kind):
    for seed in range(6):
        scene = make_scene(seed, kind, texel_density=32)
        look = sample_look(PRESETS["strong"].with_overrides(clutter=(3.0, 3.0), furniture=(3.0, 3.0)), seed)
        rs = randomise_scene(scene, look, seed)
        old = {(p.lo, p.hi, p.group) for p in scene.obstacles}  # materials may be remapped
        extra = [p for p in rs.obstacles if (p.lo, p.hi, p.group) not in old]
        props = [p for p in extra if p.kind == "prop"]
        pieces = [p for p in extra if p.kind in {f[0] for f in FURNITURE} | {"dining"}]
        assert len(props) > 10 and len(props) + len(pieces) == len(extra)
        assert {p.group for p in extra}.isdisjoint({p.group for p in scene.obstacles})
        if kind == "room" and look.home_palette:
            assert pieces, seed  # furniture (3) in home rooms
            # a piece stands where nothing else stands (what stood there was removed)
            others = [p for p in rs.obstacles if p.kind != "prop"]
            for g in {p.group for p in pieces}:
                fp = _union([footprint(p) for p in pieces if p.group == g])
                assert not any(_overlap(fp, footprint(q), 0.0) for q in others if q.group != g)
        else:
            assert not pieces
        poses = synth.camera_path(rs, 750, 25.0, seed)  # 30 s of walk
        cam = np.array([p.position for p in poses])
        for p in extra:
            x0, z0, x1, z1 = footprint(p)
            assert x0 >= 0 and z0 >= 0 and x1 <= rs.width and z1 <= rs.length
            assert p.hi[1] - p.lo[1] <= 1.8
            dx = np.maximum(np.maximum(x0 - cam[:, 0], cam[:, 0] - x1), 0)
            dz = np.maximum(np.maximum(z0 - cam[:, 2], cam[:, 2] - z1), 0)
            assert np.hypot(dx, dz).min() > 0.2, (seed, p)
            if p.lo[1] == 0.0:
                side = "left" if x0 < rs.width / 2 else "right"
                for o in rs.openings:
                    if o.side == side and (kind == "corridor" or min(x0, rs.width - x1) < 0.5):
                        assert z1 < o.z0 - 0.05 or z0 > o.z1 + 0.05
        # the input scene is untouched
        assert make_scene(seed, kind, texel_density=32).obstacles == scene.obstacles
    rng = np.random.Generator(np.random.PCG64(1))
    assert clutter_props(scene, 0.0, rng, first_group=99, existing=list(scene.obstacles)) == []


def test_home_palette_window_and_camera():
    spec = PRESETS["home"].with_overrides(home_palette=1.0, window=1.0, camera_height=(0.7, 0.7),
                                          pitch_deg=(-12.0, -12.0))
    scene = make_scene(2, "room", texel_density=32)
    look = sample_look(spec, 2)
    rs = randomise_scene(scene, look, 2)
    assert (rs.wall_material, rs.ceiling_material, rs.floor_material) == ("paint", "paint", look.floor_material)
    assert rs.tints is not None and rs.tints["wall"] == look.wall_rgb
    assert min(np.abs(np.array(rs.tints["wall"]) - np.array(w)).max() for w in HOME_WALLS) <= 0.04 * 0.95 + 1e-6
    home_mats = {m for m, _ in HOME_OBJECTS}
    assert {p.material for p in rs.obstacles} <= home_mats
    for p in rs.obstacles:  # painted, plastic and upholstered furniture in home colours
        tint = rs.tints.get(f"object {p.group} {p.material}")
        assert (tint is not None) == (p.material in ("paint", "plastic", "fabric")) or p.kind == "prop"
        if tint is not None:
            assert min(np.abs(np.array(tint) - np.array(c)).max() for c in HOME_FURNITURE) <= 0.06 * 0.95 + 0.01
    wins = [it for it in rs.wall_items if it.kind == "window"]
    assert len(wins) == 1 and wins[0].v1 <= rs.height - 0.15
    poses = synth.camera_path(rs, 100, 25.0, 2, pitch_deg=look.pitch_deg)
    ys = np.array([p.position[1] for p in poses])
    assert np.all(np.abs(ys - 0.7) < 0.05)
    assert abs(np.degrees(np.mean([p.pitch for p in poses])) + 12.0) < 2.0
    # with a building's palette the materials stay the building's
    b = make_scene(2, "room", texel_density=32, building=3)
    kept = randomise_scene(b, look, 2, keep_palette=True)
    assert (kept.wall_material, kept.floor_material) == (b.wall_material, b.floor_material)
    assert kept.tints and not {"wall", "floor", "ceiling"} & set(kept.tints)  # the furniture only


def test_window_is_a_bright_wall():
    spec = Randomisation(home_palette=1.0, window=1.0, clutter=(0.0, 0.0))
    scene = make_scene(2, "room", texel_density=32)
    rs = randomise_scene(scene, sample_look(spec, 2), 2)
    win = next(it for it in rs.wall_items if it.kind == "window")
    # look straight at the window's centre from 2 m inside the room
    u, v = (win.u0 + win.u1) / 2, (win.v0 + win.v1) / 2 + 0.15  # above the transom bar
    pos = {"left": (2.0, v, u), "right": (rs.width - 2.0, v, u), "back": (u, v, 2.0),
           "front": (u, v, rs.length - 2.0)}[win.side]
    yaw = {"left": -math.pi / 2, "right": math.pi / 2, "back": math.pi, "front": 0.0}[win.side]
    rgb, mask, _ = synth.render(rs, synth.Pose(pos, yaw=yaw), SMALL, noise=False)
    plain, plain_mask, _ = synth.render(
        randomise_scene(scene, sample_look(spec.with_overrides(window=0.0), 2), 2),
        synth.Pose(pos, yaw=yaw), SMALL, noise=False)
    np.testing.assert_array_equal(mask, plain_mask)  # a window is part of the wall
    lum, plain_lum = rgb.astype(int).mean(axis=2), plain.astype(int).mean(axis=2)
    brighter = (lum > plain_lum + 30) & (lum > 190)
    assert brighter.mean() > 0.05  # the view out: a bright patch
    assert (mask[brighter] == 0).all()  # on wall pixels only


# -- camera effects ----------------------------------------------------------------------------
def _flat_look(**kw):
    spec = Randomisation(exposure=None, contrast=(1.0, 1.0), gain=(1.0, 1.0), flicker=0.0, gradient=(0.0, 0.0), vignette=(0.0, 0.0),
                         white_balance=(0.0, 0.0), tint=(0.0, 0.0), saturation=(1.0, 1.0),
                         gamma=(1.0, 1.0), read_noise=(3.0, 3.0), shot_noise=(0.0, 0.0),
                         defocus=(0.5, 0.5), motion_blur=(0.0, 0.0), jpeg=(0.0, 0.0))
    return sample_look(spec.with_overrides(**kw), 3)


def test_noise_gain_and_white_balance_do_what_they_say():
    grey = np.full((SMALL[1], SMALL[0], 3), 100, np.uint8)
    fx = CameraEffects(_flat_look(), SMALL, 3)
    out = fx.apply(grey, 0).astype(np.float64)
    assert abs(out.mean() - 100) < 0.5 and 2.6 < out.std() < 3.4  # read noise sigma 3
    assert not np.array_equal(fx.apply(grey, 0), fx.apply(grey, 1))  # per-frame noise
    np.testing.assert_array_equal(fx.apply(grey, 5), fx.apply(grey, 5))  # seeded
    bright = CameraEffects(_flat_look(gain=(1.5, 1.5)), SMALL, 3).apply(grey, 0)
    assert abs(bright.mean() - 150) < 1.0
    warm = CameraEffects(_flat_look(white_balance=(0.2, 0.2)), SMALL, 3).apply(grey, 0)
    r, g, b = (warm[..., k].mean() for k in range(3))
    assert r > g + 15 and b < g - 15 and abs(r / b - math.exp(0.4)) < 0.05
    shot = CameraEffects(_flat_look(read_noise=(0.0, 0.0), shot_noise=(0.5, 0.5)), SMALL, 3).apply(grey, 0)
    assert 4.5 < shot.astype(np.float64).std() < 5.5  # sqrt(0.25 * 100) = 5
    assert np.array_equal(grey, np.full_like(grey, 100))  # the input is not modified


def test_auto_exposure_and_contrast():
    dark = np.full((SMALL[1], SMALL[0], 3), 60, np.uint8)
    lk = _flat_look(exposure=(120.0, 120.0), read_noise=(0.0, 0.0))
    assert abs(CameraEffects(lk, SMALL, 3).apply(dark, 0).mean() - 60 * 2 ** 0.8) < 1.0
    two = dark.copy()
    two[:, : SMALL[0] // 2] = 80
    two[:, SMALL[0] // 2:] = 160
    out = CameraEffects(_flat_look(contrast=(1.5, 1.5), read_noise=(0.0, 0.0)), SMALL, 3).apply(two, 0)
    # about the mid grey 118 (no auto-exposure): 80 -> 61, 160 -> 181 (away from the edge's blur)
    assert abs(out[:, 10:60].mean() - 61) < 1.0 and abs(out[:, 100:150].mean() - 181) < 1.0


def test_per_frame_draws_stay_within_the_video_ranges():
    lk = sample_look(PRESETS["home"].with_overrides(jpeg=(50, 50), motion_blur=(4.0, 4.0)), 1)
    fx = CameraEffects(lk, SMALL, 1)
    params = [fx.frame_params(i) for i in range(-1, 200)]
    assert all(45 <= p["jpeg"] <= 55 for p in params)
    assert all(0 <= p["streak"] <= 4.0 for p in params) and any(p["streak"] > 2 for p in params)
    assert 0.3 < np.mean([p["streak"] == 0 for p in params]) < 0.7
    assert all(abs(math.log(p["flicker"])) < 5 * lk.flicker for p in params)
    jpeg_off = CameraEffects(sample_look(PRESETS["home"].with_overrides(jpeg=(0, 0)), 1), SMALL, 1)
    assert all(jpeg_off.frame_params(i)["jpeg"] == 0 for i in range(50))


def test_jpeg_leaves_its_blocks():
    rng = np.random.Generator(np.random.PCG64(0))
    img = (rng.random((SMALL[1], SMALL[0], 3)) * 255).astype(np.uint8)
    low = CameraEffects(_flat_look(jpeg=(10, 10), read_noise=(0.0, 0.0)), SMALL, 3).apply(img, 0)
    none = CameraEffects(_flat_look(read_noise=(0.0, 0.0)), SMALL, 3).apply(img, 0)
    assert np.abs(low.astype(int) - none.astype(int)).mean() > 5


# -- whole sets --------------------------------------------------------------------------------
def test_photometric_effects_leave_the_masks_exactly_as_they_were(tmp_path):
    plain = synth.generate(tmp_path / "plain", frames=12, seed=6, size=SMALL, every=4, scene="room")
    photo = synth.generate(tmp_path / "photo", frames=12, seed=6, size=SMALL, every=4, scene="room",
                           randomisation=PRESETS["strong"].with_overrides(
                               home_palette=0.0, clutter=(0.0, 0.0), window=0.0,
                               camera_height=None, pitch_deg=None))
    assert plain.indices == photo.indices and plain.poses == photo.poses
    assert _digest(tmp_path / "plain" / "masks") == _digest(tmp_path / "photo" / "masks")
    for i in plain.indices:
        a = read_image(tmp_path / "plain" / "images" / f"{i:06d}.png", color=True)
        b = read_image(tmp_path / "photo" / "images" / f"{i:06d}.png", color=True)
        assert np.abs(a.astype(int) - b.astype(int)).mean() > 2  # the frames did change


def test_randomised_set_is_reproducible_and_recorded(tmp_path):
    spec = PRESETS["home"].with_overrides(clutter=(1.5, 1.5), window=1.0)
    a = synth.generate(tmp_path / "a", frames=6, seed=3, size=SMALL, every=3, randomisation=spec)
    synth.generate(tmp_path / "b", frames=6, seed=3, size=SMALL, every=3, randomisation=spec)
    c = synth.generate(tmp_path / "c", frames=6, seed=4, size=SMALL, every=3, randomisation=spec)
    for sub in ("images", "prev", "masks"):
        assert _digest(tmp_path / "a" / sub) == _digest(tmp_path / "b" / sub), sub
        assert _digest(tmp_path / "a" / sub) != _digest(tmp_path / "c" / sub), sub
    assert (tmp_path / "a" / "manifest.json").read_bytes() == (tmp_path / "b" / "manifest.json").read_bytes()
    loaded = synth.Manifest.load(tmp_path / "a")
    assert loaded.randomisation == a.randomisation
    assert Randomisation.from_dict(loaded.randomisation["spec"]) == spec
    assert loaded.randomisation["look"] == sample_look(spec, 3).to_dict()
    assert a.scene_params["n_obstacles"] > synth.make_scene(3, "corridor").describe()["n_obstacles"]
    assert c.randomisation["look"] != a.randomisation["look"]
    # unrandomised sets record nothing new (their manifest is as it was)
    plain = synth.generate(tmp_path / "p", frames=2, seed=3, size=SMALL, every=1)
    d = json.loads((tmp_path / "p" / "manifest.json").read_text())
    assert plain.randomisation is None and "randomisation" not in d and "tints" not in d["scene_params"]


def test_generate_rejects_a_bad_randomisation(tmp_path):
    with pytest.raises(ValueError, match="Randomisation"):
        synth.generate(tmp_path / "x", frames=2, size=SMALL, randomisation={"gain": [1, 2]})  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown randomisation preset 'wild'"):
        synth.generate(tmp_path / "x", frames=2, size=SMALL, randomisation="wild")
    assert not (tmp_path / "x").exists()
    m = synth.generate(tmp_path / "y", frames=1, size=SMALL, randomisation="photometric")
    assert Randomisation.from_dict(m.randomisation["spec"]) == PRESETS["photometric"]


# -- the CLI -----------------------------------------------------------------------------------
def test_cli_randomise_options(tmp_path, capsys):
    out = tmp_path / "dr"
    base = ["synth", str(out), "--frames", "3", "--size", "160x120", "--every", "3", "--quiet"]
    assert main(base + ["--randomise"]) == 0
    m = synth.Manifest.load(out)
    assert Randomisation.from_dict(m.randomisation["spec"]) == PRESETS["home"]
    assert "domain-randomised" in capsys.readouterr().out
    assert main(base + ["--randomise", "photometric", "--dr", "jpeg=50:60", "--dr", "window=1",
                        "--dr", "camera-height=0.8:1.0"]) == 0
    spec = Randomisation.from_dict(synth.Manifest.load(out).randomisation["spec"])
    assert spec == PRESETS["photometric"].with_overrides(jpeg=(50, 60), window=1.0, camera_height=(0.8, 1.0))
    assert main(base + ["--dr", "pitch_deg=none"]) == 0  # --dr alone: the default preset
    spec = Randomisation.from_dict(synth.Manifest.load(out).randomisation["spec"])
    assert spec == PRESETS["home"].with_overrides(pitch_deg=None)
    assert main(base + ["--randomise", "none"]) == 0
    assert synth.Manifest.load(out).randomisation is None


@pytest.mark.parametrize("extra, message", [
    (["--randomise", "wild"], "--randomise must be one of home, photometric, geometry, strong, none"),
    (["--dr", "jpeg=50:200"], "jpeg 50:200 out of range"),
    (["--dr", "gain=2:1"], "lo <= hi"),
    (["--dr", "gain=x"], "not a number"),
    (["--dr", "gain=1:2:3"], "not a number"),
    (["--dr", "gain"], "NAME=LO:HI"),
    (["--dr", "blur=1:2"], "unknown parameter 'blur'"),
    (["--dr", "window=0.2:0.4"], "takes one number"),
    (["--dr", "gain=none"], "only camera_height, pitch_deg, exposure can be none"),
    (["--randomise", "none", "--dr", "gain=1:2"], "cannot go with --randomise none"),
])
def test_cli_bad_randomisation_exits_2_with_one_line(tmp_path, capsys, extra, message):
    out = tmp_path / "x"
    assert main(["synth", str(out), "--quiet", "--frames", "2", *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("monoobs: error:") and message in err and "\n" not in err, err
    assert not out.exists()


def test_every_parameter_is_documented():
    doc = Randomisation.__doc__ or ""
    text = (Path(__file__).resolve().parents[2] / "docs" / "synth.md").read_text()
    for f in fields(Randomisation):
        assert f"{f.name} :" in doc, f.name
        assert f"`{f.name}`" in text, f.name


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_every_preset_renders_a_room_and_a_corridor(tmp_path, preset):
    for kind in ("room", "corridor"):
        m = synth.generate(tmp_path / kind, frames=2, seed=2, size=SMALL, every=1, scene=kind,
                           randomisation=PRESETS[preset])
        img = read_image(tmp_path / kind / "images" / "000001.png", color=True)
        mask = read_image(tmp_path / kind / "masks" / "000001.png")
        assert img.shape == (120, 160, 3) and 20 < img.mean() < 235 and img.std() > 5
        assert set(np.unique(mask)) <= {0, 1, 2, 3} and len(np.unique(mask)) >= 2
        assert Randomisation.from_dict(m.randomisation["spec"]) == PRESETS[preset]
